// firn SCENE.toml [--set KEY=VALUE]... [--output DIR] [--check] [PETSc options]
//
// Rank 0 reads and validates the scene; every rank parses the same text (after the overrides),
// so all ranks agree on the scene without broadcasting structs. Bad input stops every rank with
// exit status 1 before anything is written.
#include <petscsys.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <new>
#include <cstdio>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "firn/check_petsc.hpp"
#include "firn/collective.hpp"
#include "firn/io.hpp"
#include "firn/scene.hpp"
#include "firn/scene_input.hpp"
#include "firn/run.hpp"
#include "firn/signals.hpp"

namespace {

const char* usage =
    "usage: firn SCENE.toml [--set KEY=VALUE]... [--output DIR] [--restart latest|auto|FILE]\n"
    "            [--max-wall SECONDS] [--check] [PETSc options]\n"
    "  --set KEY=VALUE  override a scene key with a TOML value (e.g. --set time.end=0.2,\n"
    "                   --set bodies.0.upper=[0.2,0.4]); validated like the file\n"
    "  --output DIR     write output to DIR, the name taken literally (not a TOML string);\n"
    "                   overrides output.directory\n"
    "  --restart WHICH  continue from a checkpoint in the output directory: latest (the newest),\n"
    "                   auto (the newest if there is one, else start afresh) or a FILE\n"
    "  --max-wall S     stop with a checkpoint (exit 4) before S wall seconds have passed\n"
    "  --check          validate the scene, print particles, grid, memory and first dt, exit\n"
    "  --ignore-limits  run even if the estimate exceeds the memory, frame or disk limits\n"
    "  -OPTION [VALUE]  PETSc options, e.g. -log_view; an unknown option is an error\n";

struct Arguments {
  std::string scene;
  std::vector<std::string> overrides;
  std::optional<std::string> output;  // --output DIR, as given
  std::string restart;
  std::string max_wall;
  bool check = false, help = false, ignore_limits = false;
  std::vector<std::string> petsc;  // argv[0] and PETSc's options, for PetscInitialize
  std::string error;
};

/// Split the command line: firn's own flags start with "--", PETSc options with "-" (a
/// following word not starting with "-" is the option's value), the first other word is the scene.
Arguments parse_arguments(int argc, char** argv) {
  Arguments a;
  a.petsc.push_back(argv[0]);
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](const std::string& flag) -> std::string {
      if (arg.size() > flag.size() && arg[flag.size()] == '=') return arg.substr(flag.size() + 1);
      if (i + 1 < argc) return argv[++i];
      a.error = flag + " needs a value";
      return "";
    };
    if (arg == "--help" || arg == "-h" || arg == "-help") {
      a.help = true;
    } else if (arg == "--check") {
      a.check = true;
    } else if (arg == "--ignore-limits") {
      a.ignore_limits = true;
    } else if (arg.rfind("--set", 0) == 0 && (arg.size() == 5 || arg[5] == '=')) {
      a.overrides.push_back(value("--set"));
    } else if (arg.rfind("--output", 0) == 0 && (arg.size() == 8 || arg[8] == '=')) {
      a.output = value("--output");
      if (a.output->empty() && a.error.empty())
        a.error = "--output needs a directory (an empty name is not one)";
    } else if (arg.rfind("--restart", 0) == 0 && (arg.size() == 9 || arg[9] == '=')) {
      a.restart = value("--restart");
      if (a.restart.empty() && a.error.empty()) a.error = "--restart needs latest, auto or a checkpoint file";
    } else if (arg.rfind("--max-wall", 0) == 0 && (arg.size() == 10 || arg[10] == '=')) {
      a.max_wall = value("--max-wall");
    } else if (arg.rfind("--", 0) == 0) {
      a.error = "unknown flag " + arg + " (allowed: --set, --output, --restart, --max-wall, --check, --ignore-limits, --help)";
    } else if (arg.size() > 1 && arg[0] == '-') {
      a.petsc.push_back(arg);
      if (i + 1 < argc && argv[i + 1][0] != '-') a.petsc.push_back(argv[++i]);
    } else if (a.scene.empty()) {
      a.scene = arg;
    } else {
      a.error = "unexpected argument " + arg + " (only one scene file)";
    }
  }
  if (a.scene.empty() && !a.help && a.error.empty()) a.error = "no scene file given";
  return a;
}

/// A positive number of seconds for `flag`, or SceneError.
double parse_seconds(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || errno != 0 || !(x > 0) || !std::isfinite(x))
    throw firn::SceneError(flag + " " + text + ": not a number of seconds (allowed: a positive number, e.g. 3600)");
  return x;
}

/// Options PETSc reads only at PetscFinalize (so they look unused while the run is set up).
bool read_at_finalize(const std::string& name) {
  for (const char* prefix : {"log", "options_", "malloc", "memory_view", "objects_dump", "info", "viewfromoptions"})
    if (name.rfind(prefix, 0) == 0) return true;
  return false;
}

/// Every PETSc option given must have been used by now (typos must not be silently ignored).
void check_unused_options() {
  PetscInt n = 0;
  char **names = nullptr, **values = nullptr;
  FIRN_PETSC(PetscOptionsLeftGet(nullptr, &n, &names, &values));
  std::string unknown;
  for (PetscInt k = 0; k < n; ++k)
    if (!read_at_finalize(names[k])) unknown += std::string(unknown.empty() ? "" : ", ") + "-" + names[k];
  FIRN_PETSC(PetscOptionsLeftRestore(nullptr, &n, &names, &values));
  if (!unknown.empty())
    throw firn::SceneError("unknown option(s) " + unknown +
                           " (allowed: firn's --set, --output, --check, and PETSc options this run uses, "
                           "e.g. -log_view, -da_processors_x)");
}

/// Collective: rank 0 reads the scene file and every rank gets its text, or every rank throws
/// the same SceneError.
std::string read_scene_file(MPI_Comm comm, const std::string& path) {
  std::string text;
  firn::run_on_root<firn::SceneError>(comm, "scene file " + path, [&] { text = firn::read_scene_file(path); });
  return firn::broadcast_string(comm, std::move(text), 0, "scene file " + path);
}

}  // namespace

int main(int argc, char** argv) {
  Arguments args = parse_arguments(argc, argv);
  std::vector<char*> pargv;
  for (std::string& s : args.petsc) pargv.push_back(s.data());
  pargv.push_back(nullptr);
  int pargc = int(args.petsc.size());
  char** pargs = pargv.data();
  if (PetscInitialize(&pargc, &pargs, nullptr, nullptr) != 0) return 1;
  firn::install_stop_handlers();  // replaces PETSc's; during the set-up a signal exits at once
  MPI_Comm comm = PETSC_COMM_WORLD;
  MPI_Comm_set_errhandler(comm, MPI_ERRORS_RETURN);
  int rank = 0;
  MPI_Comm_rank(comm, &rank);

  int status = 0;
  try {
    if (args.help) {
      if (rank == 0) std::fputs(usage, stdout);
    } else {
      if (!args.error.empty()) throw firn::SceneError(args.error + "\n" + usage);
      const std::string text = read_scene_file(comm, args.scene);
      firn::Scene scene = args.output ? firn::parse_scene_with_output(text, args.scene, args.overrides, *args.output)
                                      : firn::parse_scene(text, args.scene, args.overrides);
      if (!args.max_wall.empty()) scene.time.max_wall_seconds = parse_seconds("--max-wall", args.max_wall);
      if (scene.output.enabled) {
        // Rank 0 checks (creating nothing: bad input must leave no trace); all ranks agree.
        firn::run_on_root<firn::SceneError>(comm, "output directory",
                                            [&] { firn::check_output_directory(scene.output.directory); });
      }
      firn::RunOptions options;
      options.check_only = args.check;
      options.restart = args.restart;
      options.ignore_limits = args.ignore_limits;
      options.after_setup = check_unused_options;
      status = firn::run_scene(comm, scene, options);
    }
  } catch (const firn::SceneError& e) {
    // Bad input: every rank got here with the same message; rank 0 says it, nothing was written.
    if (rank == 0) std::fprintf(stderr, "firn: error: %s\n", e.what());
    status = 1;
  } catch (const firn::StepFailure& e) {
    if (rank == 0) std::fprintf(stderr, "firn: run stopped: %s\n", e.what());
    status = 2;
  } catch (const firn::OutputFailure& e) {
    // A write failed (on one rank or all): the ranks agreed, every rank is here.
    if (rank == 0) std::fprintf(stderr, "firn: error: %s\n", e.what());
    status = 3;
    if (firn::output_files_abandoned()) {  // HDF5's clean-up would hang on them: end here
      std::fflush(stderr);
      MPI_Barrier(comm);
      MPI_Abort(comm, 3);
    }
  } catch (const firn::Interrupted& e) {
    if (rank == 0) std::fprintf(stderr, "firn: %s\n", e.what());
    status = 4;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "firn: error: out of memory on rank %d while %s (firn --check prints the estimate)\n", rank,
                 firn::run_phase());
    std::fflush(stderr);
    MPI_Abort(comm, 3);
  } catch (const std::exception& e) {
    // A failure on this rank only: the others may be waiting in a collective, so abort them.
    std::fprintf(stderr, "firn: rank %d: error: %s\n", rank, e.what());
    std::fflush(stderr);
    MPI_Abort(comm, 3);
  }
  PetscFinalize();
  return status;
}
