#!/usr/bin/python3
"""Bad input at the command line: `firn` must refuse it before writing anything.

Usage: bad_input_cli.py FIRN_EXECUTABLE BAD_INPUTS_DIR

For every case below, runs `firn SCENE [--set KEY=VALUE ...] [PETSc options] --output <fresh tmp
dir>/out` with the fresh tmp dir as the working directory, and checks that
  - the exit status is 1 (bad input, README's "Exit status"), and stderr holds one message,
  - stderr contains every expected substring (the key path, and the line:column where the
    mistake is in a file), so the message names the problem,
  - nothing was written: <tmp>/out does not exist and the tmp dir is still empty.
Prints one PASS/FAIL line per case and exits non-zero if any case failed.

The files are tests/bad_inputs/good.toml (a valid scene) with one mistake each; the same
messages are unit-tested in tests/scene_test.cpp. Inputs too large to keep in the repository (a
50,000-part dotted key, which crashed toml++ 3.3.0 with a stack overflow; a 4 MiB scene; a 70 KB
line) are written by input_limit_cases, with the scene paths that are not files (a directory, a
FIFO); tests/hardening_scene_cli.py runs those, and the other input-limit cases
(LIMIT_FILE_CASES, LIMIT_SET_CASES), on 2 ranks.
"""
import os
import subprocess
import sys
import tempfile

import firn_run

LIMITS = "(allowed: at most 64 levels: table-header and dotted-key parts, arrays, inline tables)"

# file (in BAD_INPUTS_DIR) -> substrings stderr must contain
FILE_CASES = {
    "syntax_error.toml": ["syntax_error.toml:7:13:", "TOML syntax error"],
    "unknown_key.toml": ["unknown_key.toml:8:1:", "domain.foo: unknown key", "allowed: dim, lower, upper"],
    "unknown_table.toml": ["unknown_table.toml:15:", "solver: unknown key"],
    "wrong_type.toml": ["wrong_type.toml:4:7:", "domain.dim", '"two" is a string, expected an integer'],
    "integer_for_string.toml": ["integer_for_string.toml:24:9:", "materials.water.model",
                                "3 is an integer, expected a string"],
    "negative_density.toml": ["negative_density.toml:20:11:", "materials.jelly.density", "out of range"],
    "negative_modulus.toml": ["negative_modulus.toml:20:18:", "materials.jelly.youngs_modulus", "out of range"],
    "poisson_ratio.toml": ["poisson_ratio.toml:21:17:", "materials.jelly.poisson_ratio: 0.5 is out of range",
                           "-1 < poisson_ratio < 0.5"],
    "zero_cell_size.toml": ["zero_cell_size.toml:7:13:", "domain.cell_size: 0 is out of range"],
    "negative_cell_size.toml": ["negative_cell_size.toml:7:13:", "domain.cell_size: -0.05 is out of range"],
    "domain_upper_le_lower.toml": ["domain_upper_le_lower.toml:6:9:", "domain.upper", "not greater than lower",
                                   "axis y"],
    "box_upper_le_lower.toml": ["box_upper_le_lower.toml:31:9:", "bodies.0.upper", "not greater than lower",
                                "axis x"],
    "body_outside.toml": ["body_outside.toml:36:10:", "bodies.1.center", "body 1 (sphere)",
                          "outside the domain on axis y"],
    "body_no_particles.toml": ["body_no_particles.toml:33:1:", "body 1 has no particles",
                               "smaller than the lattice spacing"],
    "undefined_material.toml": ["undefined_material.toml:28:12:", "bodies.0.material",
                                '"stone" is not a defined material (allowed: jelly, water)'],
    "ppc_not_power.toml": ["ppc_not_power.toml:32:22:", "bodies.0.particles_per_cell", "5 is not k^2"],
    "non_integer_cells.toml": ["non_integer_cells.toml:7:13:", "domain.cell_size", "33.33", "not a whole number"],
    "too_few_cells.toml": ["too_few_cells.toml:7:13:", "domain.cell_size", "at least 2 cells"],
    "cylinder_2d.toml": ["cylinder_2d.toml:35:9:", "bodies.1.shape", "only available in 3-D"],
    "wrong_array_length.toml": ["wrong_array_length.toml:5:9:", "domain.lower", "has 3 elements, expected 2"],
    "foreign_model_key.toml": ["foreign_model_key.toml:22:1:", "materials.jelly.bulk_modulus",
                               'unknown key for model "neo_hookean"', "youngs_modulus"],
    "unknown_cone.toml": ["unknown_cone.toml:29:8:", "materials.sand.cone", '"circumscribed" is not a valid cone',
                          "allowed: plane_strain, triaxial_compression, triaxial_extension"],
    "inscribed_cone_2d.toml": ["inscribed_cone_2d.toml:29:8:", "materials.sand.cone",
                               '"inscribed" is only available in 3-D',
                               "allowed in 2-D: plane_strain, triaxial_compression, triaxial_extension"],
    "foreign_shape_key.toml": ["foreign_shape_key.toml:32:1:", "bodies.0.radius", 'unknown key for shape "box"'],
    "missing_required.toml": ["missing_required.toml:12:1:", "time.end: missing required key"],
    "bad_boundary.toml": ["bad_boundary.toml:10:12:", "domain.faces.y_lower.boundary", '"glue"',
                          "allowed: sticky, slip, separate, open"],
    "z_face_2d.toml": ["z_face_2d.toml:9:", "domain.faces.z_lower", "unknown key in 2-D"],
    "dt_larger_than_end.toml": ["dt_larger_than_end.toml:14:6:", "time.dt", "larger than time.end"],
    "collider_zero_normal.toml": ["collider_zero_normal.toml:42:10:", "colliders.0.normal",
                                  "is not a usable normal", "non-zero"],
    "empty.toml": ["empty.toml: domain: missing required key"],
    "implicit_unknown_key.toml": ["implicit_unknown_key.toml:18:1:", "implicit.max_iterations: unknown key",
                                  "allowed: tolerance, max_newton, max_retries, preconditioner, lagged_solves"],
    "implicit_tolerance.toml": ["implicit_tolerance.toml:17:13:", "implicit.tolerance: 0.0 is out of range",
                                "allowed: tolerance > 0"],
    "implicit_explicit_integrator.toml": ["implicit_explicit_integrator.toml:15:1:", "implicit: the [implicit] table",
                                          'needs time.integrator = "implicit"'],
    "checkpoints_kept_zero.toml": ["checkpoints_kept_zero.toml:42:20:", "output.checkpoints_kept: 0 is out of range",
                                   "allowed: checkpoints_kept >= 1"],
    "checkpoint_interval_negative.toml": ["checkpoint_interval_negative.toml:42:23:",
                                          "output.checkpoint_interval: -1.0 is out of range",
                                          "allowed: checkpoint_interval >= 0"],
    "max_wall_negative.toml": ["max_wall_negative.toml:14:20:", "time.max_wall_seconds: -5 is out of range",
                               "allowed: max_wall_seconds >= 0"],
}

# What toml++ 3.3.0 must not see (src/scene_input.cpp): refused before it is parsed. (Also run
# on 2 ranks by tests/hardening_scene_cli.py.)
LIMIT_FILE_CASES = {
    "table_header_paren.toml": ["table_header_paren.toml:44:2: TOML syntax error: expected a key in the table "
                                "header, saw '('"],
    "invalid_utf8.toml": ["invalid_utf8.toml:2:17: invalid UTF-8: byte 0xFF at byte offset 105 (allowed: UTF-8 text)"],
    "deep_dotted_key.toml": ["deep_dotted_key.toml:45:", "nested at least 67 deep " + LIMITS],
    "deep_table_header.toml": ["deep_table_header.toml:44:", "nested at least 65 deep " + LIMITS],
    "deep_array.toml": ["deep_array.toml:45:68:", "nested 65 deep " + LIMITS],
    "array_close_brace.toml": ["array_close_brace.toml:37:11: TOML syntax error: expected a value or ']' in the "
                               "array, saw '}'"],
    # toml++ asks whether U+01FF is whitespace: undefined behaviour (found by the fuzzer)
    "non_ascii_key.toml": ["non_ascii_key.toml:45:2: TOML syntax error: '\u01ff' outside a string or comment "
                           "(allowed there: ASCII only)"],
}
FILE_CASES.update(LIMIT_FILE_CASES)

# name -> (--set arguments applied to good.toml, substrings stderr must contain)
SET_CASES = {
    "set_index_out_of_range": (["bodies.5.upper=[0.2,0.4]"],
                               ["good.toml: --set bodies.5.upper", "index 5 is out of range"]),
    "set_no_equals": (["time.end"], ["good.toml: --set time.end", "expected KEY=VALUE"]),
    "set_empty_key": (["=1.0"], ["good.toml: --set =1.0", "empty KEY"]),
    "set_unparsable_value": (["time.end=[1,"], ["good.toml: --set time.end", "cannot parse"]),
    "set_out_of_range": (["materials.jelly.poisson_ratio=0.6"],
                         ["good.toml: --set materials.jelly.poisson_ratio", "0.6 is out of range"]),
    "set_unknown_key": (["domain.foo=1"], ["good.toml: --set domain.foo", "unknown key"]),
    "set_body_outside": (["domain.upper=[1.0, 0.3]"],
                         ["good.toml: --set domain.upper", "bodies.1.center", "outside the domain"]),
    "set_implicit_with_explicit": (["implicit.max_newton=10"],
                                   ["good.toml: --set implicit.max_newton", 'needs time.integrator = "implicit"']),
}

LIMIT_SET_CASES = {
    # A 50,000-part key crashed toml++ 3.3.0 (a stack overflow); the message shows the key cut short.
    "set_key_50000_parts": ([".".join(["a"] * 50000) + "=1"],
                            ["good.toml: --set a.a.a.a", "... (99999 bytes): the override is 100001 bytes long "
                             "(allowed: at most 65536 bytes)"]),
    "set_key_100_parts": ([".".join(["a"] * 100) + "=1"],
                          ["good.toml: --set a.a.a.a", "the key has 100 parts (allowed: at most 64)"]),
    "set_value_deep": (["physics.x=" + "[" * 70 + "]" * 70], ["good.toml: --set physics.x: ", "nested 65 deep " + LIMITS]),
    # \udcff: the byte 0xFF on the command line (os.fsencode's surrogateescape)
    "set_invalid_utf8": (['time.end="\udcff"'], ["good.toml: --set time.end: invalid UTF-8: byte 0xFF at byte "
                                                 "offset 10 of the override (allowed: UTF-8 text)"]),
}
SET_CASES.update(LIMIT_SET_CASES)

# name -> (PETSc options after good.toml, substrings stderr must contain). An option nothing
# reads is an error (src/main.cpp), also under the implicit solver's prefix with the explicit one.
OPTION_CASES = {
    "unknown_petsc_option": (["-implicit_snes_bogus", "1"], ["unknown option(s) -implicit_snes_bogus"]),
}

TIMEOUT_SECONDS = 120


def input_limit_cases(good, scratch):
    """(name, firn arguments, expected stderr parts) for the limits on the scene file that need
    inputs written at run time (into the directory `scratch`): sizes the repository should not
    hold, a directory and a FIFO as the scene."""
    text = open(good, encoding="utf-8").read()

    def scene(name, extra):
        path = os.path.join(scratch, name)
        with open(path, "w", encoding="utf-8") as f:
            f.write(text + extra)
        return path

    lines = text.count("\n")
    dotted_50000 = scene("dotted_key_50000.toml", "[output.x]\n" + ".".join(["a"] * 50000) + " = 1\n")
    dotted_30000 = scene("dotted_key_30000.toml", "[output.x]\n" + ".".join(["a"] * 30000) + " = 1\n")
    long_line = scene("long_line.toml", "# " + "x" * 70000 + "\n")
    too_large = scene("too_large.toml", ("# " + "x" * 1000 + "\n") * 4200)
    fifo = os.path.join(scratch, "fifo.toml")
    os.mkfifo(fifo)
    return [
        ("dotted_key_50000", [dotted_50000], [dotted_50000 + ":%d:1: line %d is 100003 bytes long "
                                              "(allowed: at most 65536 bytes per line)" % (lines + 2, lines + 2)]),
        ("dotted_key_30000", [dotted_30000], [dotted_30000 + ":%d:" % (lines + 2), "nested at least 67 deep " + LIMITS]),
        ("long_line", [long_line], [long_line + ":%d:1: line %d is 70002 bytes long" % (lines + 1, lines + 1)]),
        ("too_large", [too_large], [too_large + ": the scene file is %d bytes, too large (allowed: at most 4194304 "
                                    "bytes, 4 MiB)" % os.path.getsize(too_large)]),
        ("scene_is_directory", [scratch], [scratch + ": is a directory, not a scene file (allowed: a regular file)"]),
        ("scene_is_fifo", [fifo], [fifo + ": is a FIFO (named pipe), not a scene file (allowed: a regular file)"]),
    ]


def run_case(name, firn, args, expected, output=None, ranks=None, timeout=TIMEOUT_SECONDS):
    """Runs firn in a fresh empty directory (under mpirun on `ranks` ranks if given); returns a
    list of problems (empty = pass)."""
    with tempfile.TemporaryDirectory(prefix="firn_bad_input_") as tmp:
        out = output if output is not None else os.path.join(tmp, "out")
        cmd = [firn] + args + ["--output", out]
        env = None
        if ranks:
            cmd, env = firn_run.firn_command(firn, ranks, cmd[1:]), firn_run.mpi_env()
        try:
            proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, errors="replace",
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            return ["timed out after %d s: %s" % (timeout, " ".join(cmd)[:300])]
        problems = []
        if proc.returncode != 1:
            problems.append("exit status %d, expected 1 (bad input)" % proc.returncode)
        if proc.stderr.count("firn: error:") != 1:
            problems.append("%d error messages, expected one (rank 0's)" % proc.stderr.count("firn: error:"))
        for part in expected:
            if part not in proc.stderr:
                problems.append("stderr lacks %r" % part)
        if os.path.exists(out):
            problems.append("output directory %s was created" % out)
        left = os.listdir(tmp)
        if left:
            problems.append("files written to the working directory: %s" % ", ".join(sorted(left)))
        if problems:
            problems.append("command: %s\n    stderr: %s" % (" ".join(cmd)[:300], proc.stderr.strip()[:2000]))
        return problems


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    firn = os.path.abspath(sys.argv[1])
    inputs = os.path.abspath(sys.argv[2])
    good = os.path.join(inputs, "good.toml")

    cases = []  # (name, args, expected, output override)
    for file, expected in FILE_CASES.items():
        cases.append((file, [os.path.join(inputs, file)], expected, None))
    for name, (sets, expected) in SET_CASES.items():
        args = [good]
        for s in sets:
            args += ["--set", s]
        cases.append((name, args, expected, None))
    for name, (options, expected) in OPTION_CASES.items():
        cases.append((name, [good] + options, expected, None))
    missing = os.path.join(inputs, "no_such_scene.toml")
    cases.append(("missing_scene_file", [missing], [missing, "cannot read scene file"], None))
    # A valid scene, but the output directory cannot be created (/proc refuses new entries).
    cases.append(("unwritable_output", [good], ["/proc/firn_cannot_write"], "/proc/firn_cannot_write/out"))
    scratch = tempfile.TemporaryDirectory(prefix="firn_bad_input_files_")
    for name, args, expected in input_limit_cases(good, scratch.name):
        cases.append((name, args, expected, None))

    # Every bad file must be covered by the table (a new file without expectations is a bug).
    listed = set(FILE_CASES) | {"good.toml"}
    unlisted = sorted(f for f in os.listdir(inputs) if f.endswith(".toml") and f not in listed)

    failures = 0
    for name, args, expected, output in cases:
        problems = run_case(name, firn, args, expected, output)
        print("%s %s" % ("FAIL" if problems else "PASS", name))
        for p in problems:
            print("    " + p)
        failures += bool(problems)
    for f in unlisted:
        print("FAIL %s: in %s but not in FILE_CASES" % (f, inputs))
        failures += 1
    print("%d of %d cases passed" % (len(cases) + len(unlisted) - failures, len(cases) + len(unlisted)))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
