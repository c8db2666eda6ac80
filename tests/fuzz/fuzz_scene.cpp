// libFuzzer target for the scene parser: firn::parse_scene and the --set overrides.
//
// An input is a scene file, optionally followed by a separator line "#--set" and then one
// override per line, each passed to parse_scene as one --set argument:
//
//   [domain]
//   ...
//   #--set
//   time.end=0.2
//   bodies.0.upper=[0.2, 0.4]
//
// (The separator is a TOML comment, so an input without overrides is just a scene file, and
// inputs/*.toml and tests/bad_inputs/*.toml serve as seeds unchanged.)
//
// A firn::SceneError is the expected rejection of bad input. Anything else is a finding: another
// exception (reported, then abort()), a crash, a sanitizer report, a time-out. On an accepted
// scene the target also checks what the rest of Firn relies on:
//   - every body holds at least one particle (count_body_particles > 0), when counting is cheap;
//   - Scene::text (what the output stores as scene.toml) parses again, without the overrides, to
//     the same grid, integrator and [implicit] settings, materials, bodies and colliders, the
//     same keys to the bit in the same material order (Scene::physics_keys) and the same output.
// The fuzz build compiles toml++ itself header-only with its assertions (CMakeLists.txt), so an
// input that breaks an assumption of its parser is a finding too.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>
#include <vector>

#include "firn/scene.hpp"

namespace {

constexpr std::string_view separator = "#--set";
// More overrides only make an input slower, not more interesting.
constexpr std::size_t max_overrides = 32;
// Lattice points count_body_particles may visit for one body. A fuzzed scene can validly ask for
// 1e12 particles; counting those is the solver's job, not a fuzzing target (it would only time out).
constexpr double max_lattice_points = 1e6;

[[noreturn]] void finding(const std::string& what) {
  std::fprintf(stderr, "firn_fuzz_scene: FINDING: %s\n", what.c_str());
  std::abort();
}

/// Splits the input into the scene text and the override lines.
void split_input(std::string_view in, std::string& text, std::vector<std::string>& overrides) {
  // The separator must be a whole line: at the start of the input or after a '\n'.
  std::size_t at = std::string_view::npos;
  for (std::size_t pos = in.find(separator); pos != std::string_view::npos; pos = in.find(separator, pos + 1)) {
    const bool line_start = pos == 0 || in[pos - 1] == '\n';
    const std::size_t end = pos + separator.size();
    const bool line_end = end == in.size() || in[end] == '\n';
    if (line_start && line_end) {
      at = pos;
      break;
    }
  }
  if (at == std::string_view::npos) {
    text = std::string(in);
    return;
  }
  text = std::string(in.substr(0, at));
  std::string_view rest = in.substr(std::min(in.size(), at + separator.size() + 1));
  while (!rest.empty() && overrides.size() < max_overrides) {
    const std::size_t nl = rest.find('\n');
    overrides.emplace_back(rest.substr(0, nl));
    rest = nl == std::string_view::npos ? std::string_view() : rest.substr(nl + 1);
  }
}

/// Lattice points count_body_particles would visit for body b (as a double: it can be huge).
double lattice_points_visited(const firn::Scene& s, const firn::BodySpec& b) {
  std::array<std::int64_t, 3> first, last;
  firn::body_cell_range(s.domain, b, first, last);
  const double k = firn::lattice_per_axis(b.particles_per_cell, s.domain.dim);
  double n = 1;
  for (int d = 0; d < s.domain.dim; ++d) n *= static_cast<double>(last[d] - first[d] + 1) * k;
  return n;
}

void check_accepted(const firn::Scene& s, const std::string& file) {
  std::vector<std::size_t> counts(s.bodies.size(), 0);  // 0: not counted (too large)
  for (std::size_t i = 0; i < s.bodies.size(); ++i) {
    if (lattice_points_visited(s, s.bodies[i]) > max_lattice_points) continue;
    counts[i] = firn::count_body_particles(s, static_cast<int>(i));
    if (counts[i] == 0) finding("accepted body " + std::to_string(i) + " has no particles");
  }

  // The stored scene text must reproduce the scene (run_checks.py relies on it for real runs).
  firn::Scene again;
  try {
    again = firn::parse_scene(s.text, file);
  } catch (const firn::SceneError& e) {
    finding(std::string("Scene::text of an accepted scene is rejected: ") + e.what());
  }
  if (again.domain.dim != s.domain.dim || again.domain.cells != s.domain.cells ||
      again.materials.size() != s.materials.size() || again.bodies.size() != s.bodies.size() ||
      again.colliders.size() != s.colliders.size())
    finding("Scene::text parses to a different scene (dim, cells, materials, bodies or colliders)");
  if (again.time.integrator != s.time.integrator || again.implicit.tolerance != s.implicit.tolerance ||
      again.implicit.max_newton != s.implicit.max_newton || again.implicit.max_retries != s.implicit.max_retries ||
      again.implicit.preconditioner != s.implicit.preconditioner)
    finding("Scene::text parses to a different integrator or [implicit] settings");
  for (std::size_t i = 0; i < s.bodies.size(); ++i)
    if (counts[i] != 0 && firn::count_body_particles(again, static_cast<int>(i)) != counts[i])
      finding("Scene::text gives body " + std::to_string(i) + " a different particle count");
  // Exactly the same run: every key a checkpoint compares (all but [output], time.end and
  // time.max_wall_seconds, numbers to the bit; the materials in index order), and the output.
  if (again.physics_keys != s.physics_keys)
    finding("Scene::text parses to other keys or another material order:\n" + s.physics_keys + "--- again:\n" +
            again.physics_keys);
  if (again.time.end != s.time.end || again.time.max_wall_seconds != s.time.max_wall_seconds ||
      again.output.directory != s.output.directory || again.output.interval != s.output.interval)
    finding("Scene::text parses to another time.end, max_wall_seconds or [output]");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string text;
  std::vector<std::string> overrides;
  split_input(std::string_view(reinterpret_cast<const char*>(data), size), text, overrides);
  const std::string file = "fuzz.toml";
  try {
    const firn::Scene s = firn::parse_scene(text, file, overrides);
    check_accepted(s, file);
  } catch (const firn::SceneError&) {
    // the expected rejection of a bad scene
  } catch (const std::exception& e) {
    finding(std::string("unexpected exception: ") + e.what());
  } catch (...) {
    finding("unexpected exception of unknown type");
  }
  return 0;
}
