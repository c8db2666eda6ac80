#!/usr/bin/env python3
"""The scene's way in and out, end to end through the firn command under mpirun (issue 12).

    hardening_scene_cli.py CHECK FIRN WORKDIR [--ranks N]

CHECK is one of:
  repeat          exact repetition: a scene whose materials are not in alphabetical order
                  ([materials.zinc] before [materials.apple]) run with --set overrides; the
                  scene.toml it wrote, run again into another directory, gives the same
                  particles bit for bit in every frame (every dataset byte-equal, `material`
                  included), and writes the same scene.toml but for output.directory
  output_literal  --output DIR takes DIR literally: names with a backslash (a\\new, C:\\new), a
                  double quote, spaces, a tab, a line break and non-ASCII (ö, 雪) are each
                  written into exactly that directory (os.listdir shows it, every frame of
                  particles.xmf reads back, scene.toml records the name); --output "" exits 1
                  with a message and writes nothing
  bad_input       the input limits of the parser (tests/bad_input_cli.py's cases for them:
                  inputs that crashed toml++ 3.3.0, invalid UTF-8, a scene path that is a
                  directory or a FIFO, a too large file, a too long --set key) on N ranks:
                  exit 1 within seconds, the message once, nothing written
  stale_tmp       the .tmp files a killed run leaves (particles_*.h5.tmp, grid_*.h5.tmp,
                  particles.xmf.tmp, grid.xmf.tmp, checkpoint_*.h5.tmp) are gone once the next
                  run starts in that directory; other files stay

Exit status 0 when every check of CHECK passes, 1 otherwise; each failure is printed.
"""
import os
import sys
import tomllib

HERE = os.path.dirname(os.path.realpath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "postprocess"))
import bad_input_cli  # noqa: E402
import firn_frames  # noqa: E402
import firn_run  # noqa: E402
from restart_cli import frame_files, same_h5  # noqa: E402

SMALL = os.path.join(HERE, "scenes", "small_2d.toml")  # jelly and water, explicit, 716 particles
BAD_INPUTS = os.path.join(HERE, "bad_inputs")


def firn(args, argv, cwd, ranks=None, timeout=300):
    p, _ = firn_run.run(firn_run.firn_command(args.firn, ranks or args.ranks, argv), timeout=timeout,
                        env=firn_run.mpi_env(OMPI_MCA_mpi_yield_when_idle="1"), cwd=cwd)
    return p


def zinc_apple_scene(path):
    """tests/scenes/small_2d.toml with its materials renamed so that the file's order (the
    materials' indices) is not the alphabetical one: zinc (was jelly), then apple (was water)."""
    text = open(SMALL, encoding="utf-8").read().replace("jelly", "zinc").replace("water", "apple")
    assert text.index("[materials.zinc]") < text.index("[materials.apple]")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def scene_toml(directory):
    with open(os.path.join(directory, "scene.toml"), "rb") as f:
        return tomllib.load(f)


def check_repeat(args, work, failures):
    scene = os.path.join(work, "zinc_apple.toml")
    zinc_apple_scene(scene)
    first, again = os.path.join(work, "first"), os.path.join(work, "again")
    sets = ["time.end=0.06", "output.interval=0.02", "bodies.1.radius=0.09", "materials.zinc.youngs_modulus=1.5e5"]
    argv = [scene, "--output", first]
    for s in sets:
        argv += ["--set", s]
    if firn(args, argv, work).returncode != 0:
        failures.append("the first run failed")
        return
    if list(scene_toml(first)["materials"]) != ["zinc", "apple"]:
        failures.append(f"{first}/scene.toml lists the materials as {list(scene_toml(first)['materials'])}")
    if firn(args, [os.path.join(first, "scene.toml"), "--output", again], work).returncode != 0:
        failures.append("the run of the written scene.toml failed")
        return
    frames = frame_files(first)
    if frame_files(again) != frames or len(frames) < 3:
        failures.append(f"frames {frame_files(again)}, the first run wrote {frames}")
        return
    for f in frames:
        d = same_h5(os.path.join(first, f), os.path.join(again, f), groups=("particles",))
        if d:
            failures.append(f"{f}: {d}")
    # The material indices follow the file: body 0 (zinc, a 0.2 x 0.2 box at 4 per cell: 400
    # particles) is material 0.
    last = firn_frames.load_frame(os.path.join(first, frames[-1]))
    counts = [int((last["material"] == m).sum()) for m in (0, 1)]
    if counts[0] != 400 or counts[1] == 0:
        failures.append(f"particles per material index {counts}, expected [400, n > 0] (zinc first)")
    a, b = scene_toml(first), scene_toml(again)
    if a["output"].pop("directory") != first or b["output"].pop("directory") != again or a != b:
        failures.append("the second run's scene.toml is not the first's (but for output.directory)")
    print(f"repeat: {len(frames)} frames bit-identical, particles per material {counts}")


LITERAL_NAMES = ["a\\new", "C:\\new", 'a"b', "with space", "tab\there", "line\nbreak", "ö", "雪", "o\\tx 'q' #"]


def check_output_literal(args, work, failures):
    scene = os.path.join(work, "scene.toml")
    with open(SMALL, encoding="utf-8") as f:
        text = f.read()
    with open(scene, "w", encoding="utf-8") as f:
        f.write(text)
    for i, name in enumerate(LITERAL_NAMES):
        cwd = os.path.join(work, f"run{i}")
        os.makedirs(cwd)
        p = firn(args, [scene, "--output", name, "--set", "time.end=0.02"], cwd)
        what = f"--output {name!r}"
        if p.returncode != 0:
            failures.append(f"{what}: exit status {p.returncode}")
            continue
        if os.listdir(cwd) != [name]:
            failures.append(f"{what}: the working directory holds {os.listdir(cwd)}, expected [{name!r}]")
            continue
        out = os.path.join(cwd, name)
        try:
            frames = [firn_frames.load_frame(fr.path) for fr in firn_frames.list_frames(out)]
        except Exception as e:  # noqa: BLE001 - any failure to read is the finding
            failures.append(f"{what}: the frames do not read back: {e}")
            continue
        if len(frames) < 2 or any(len(fr["id"]) != 716 for fr in frames):
            failures.append(f"{what}: {len(frames)} frames, particles {[len(fr['id']) for fr in frames]}")
        recorded = scene_toml(out)["output"]["directory"]
        if recorded != name:
            failures.append(f"{what}: scene.toml records output.directory = {recorded!r}")
    # An empty --output is refused, not ignored (the scene's output.directory would be used).
    cwd = os.path.join(work, "empty")
    os.makedirs(cwd)
    p = firn(args, [scene, "--output", ""], cwd)
    if p.returncode != 1 or "--output needs a directory (an empty name is not one)" not in p.stderr:
        failures.append(f"--output '': exit status {p.returncode}, stderr {p.stderr.strip()[:300]!r}")
    if os.listdir(cwd):
        failures.append(f"--output '': wrote {os.listdir(cwd)}")
    print(f"output_literal: {len(LITERAL_NAMES)} names, and an empty one")


def check_bad_input(args, work, failures):
    good = os.path.join(BAD_INPUTS, "good.toml")
    cases = [(f, [os.path.join(BAD_INPUTS, f)], e) for f, e in bad_input_cli.LIMIT_FILE_CASES.items()]
    for name, (sets, expected) in bad_input_cli.LIMIT_SET_CASES.items():
        cases.append((name, [good] + [a for s in sets for a in ("--set", s)], expected))
    cases += bad_input_cli.input_limit_cases(good, work)
    for name, argv, expected in cases:
        problems = bad_input_cli.run_case(name, args.firn, argv, expected, ranks=args.ranks, timeout=60)
        print("%s %s" % ("FAIL" if problems else "PASS", name))
        failures += [f"{name}: {p}" for p in problems]


# A killed run's temporaries: removed by the next run (src/io.cpp, Output's constructor).
STALE = ["particles_000003.h5.tmp", "grid_000002.h5.tmp", "particles.xmf.tmp", "grid.xmf.tmp",
         "checkpoint_000120.h5.tmp"]
KEPT = ["notes.txt", "my_data.h5.tmp"]  # not the output's: left alone


def check_stale_tmp(args, work, failures):
    out = os.path.join(work, "out")
    os.makedirs(out)
    for name in STALE + KEPT:
        with open(os.path.join(out, name), "wb") as f:
            f.write(b"left by a killed run")
    if firn(args, [SMALL, "--output", out, "--set", "time.end=0.02", "--set", "output.grid=true"], work).returncode:
        failures.append("the run failed")
        return
    left = [n for n in STALE if os.path.exists(os.path.join(out, n))]
    if left:
        failures.append(f"stale temporaries left: {left}")
    tmp = sorted(n for n in os.listdir(out) if n.endswith(".tmp") and n not in KEPT)
    if tmp:
        failures.append(f".tmp files in the output directory after the run: {tmp}")
    gone = [n for n in KEPT if not os.path.exists(os.path.join(out, n))]
    if gone:
        failures.append(f"files that are not the output's were removed: {gone}")
    print(f"stale_tmp: {len(STALE)} temporaries removed, {len(KEPT)} other files kept")


if __name__ == "__main__":
    sys.exit(firn_run.check_main({"repeat": check_repeat, "output_literal": check_output_literal,
                                  "bad_input": check_bad_input, "stale_tmp": check_stale_tmp}, __doc__))
