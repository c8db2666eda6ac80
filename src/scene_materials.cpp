// The [materials.NAME] tables of a scene: which keys each model takes, their defaults and
// ranges (read_materials), and a body's reference to a material by name (material_index).
#include "scene_sections.hpp"

#include <algorithm>
#include <limits>
#include <utility>

namespace firn {

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();
using Names = std::vector<std::string>;

MaterialSpec read_material(const TomlReader& c, const std::string& name, const toml::table& t) {
  const std::string p = "materials." + name;
  MaterialSpec m;
  m.name = name;
  m.model = c.choice(t, "model", p,
                     {MaterialModel::neo_hookean, MaterialModel::fixed_corotated, MaterialModel::fluid,
                      MaterialModel::snow, MaterialModel::drucker_prager},
                     std::optional<MaterialModel>());
  // Keys of another model are errors rather than ignored: a bulk_modulus on a solid is a typo or
  // a misunderstanding, and silently dropping it would run a different material than intended.
  Names keys{"model", "density"};
  switch (m.model) {
    case MaterialModel::fluid: keys.insert(keys.end(), {"bulk_modulus", "gamma", "viscosity"}); break;
    case MaterialModel::snow:
      keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio", "critical_compression", "critical_stretch",
                               "hardening", "max_hardening"});
      break;
    case MaterialModel::drucker_prager:
      keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio", "friction_angle", "cohesion", "friction_hardening",
                               "h0", "h1", "h2", "h3", "volume_correction"});
      break;
    default: keys.insert(keys.end(), {"youngs_modulus", "poisson_ratio"}); break;
  }
  c.check_keys(t, p, keys, std::string("unknown key for model \"") + to_string(m.model) + "\"");
  const bool snow = m.model == MaterialModel::snow;
  // Snow's defaults are the paper's (E0 = 1.4e5 Pa, nu = 0.2, rho = 400).
  m.density = c.number(t, "density", p, snow ? 400.0 : 1000.0, positive());
  if (m.model == MaterialModel::fluid) {
    m.bulk_modulus = c.number(t, "bulk_modulus", p, 2e5, positive());
    m.gamma = c.number(t, "gamma", p, 7.0, positive());
    m.viscosity = c.number(t, "viscosity", p, 0.0, non_negative());
    return m;
  }
  m.youngs_modulus = c.number(t, "youngs_modulus", p, snow ? 1.4e5 : 1e5, positive());
  m.poisson_ratio = c.number(t, "poisson_ratio", p, snow ? 0.2 : 0.3, Range{-1, 0.5, false, false});
  if (snow) {
    m.critical_compression = c.number(t, "critical_compression", p, 2.5e-2, Range{0, 1, false, false});
    m.critical_stretch = c.number(t, "critical_stretch", p, 7.5e-3, non_negative());
    m.hardening = c.number(t, "hardening", p, 10.0, non_negative());
    if (t.contains("max_hardening")) m.max_hardening = c.number(t, "max_hardening", p, 1.0, Range{1, inf});
  }
  if (m.model == MaterialModel::drucker_prager) {
    m.friction_angle = c.number(t, "friction_angle", p, 30.0, Range{0, 90, true, false});
    m.cohesion = c.number(t, "cohesion", p, 0.0, non_negative());
    m.friction_hardening = c.boolean(t, "friction_hardening", p, false);
    m.h0 = c.number(t, "h0", p, 35.0, Range{0, 90, true, false});
    m.h1 = c.number(t, "h1", p, 9.0, non_negative());
    m.h2 = c.number(t, "h2", p, 0.2, non_negative());
    m.h3 = c.number(t, "h3", p, 10.0, non_negative());
    m.volume_correction = c.boolean(t, "volume_correction", p, false);
  }
  return m;
}

/// Where an entry was written, for keeping file order (toml++ tables are sorted by key).
/// Entries from the file come first, in file order; entries made by --set after them.
std::pair<int, toml::source_position> written_at(const toml::key& key, const std::string& file) {
  const toml::source_region& r = key.source();
  if (r.begin.line > 0 && r.path && *r.path == file) return {0, r.begin};
  return {1, {}};
}

}  // namespace

std::vector<MaterialSpec> read_materials(const TomlReader& c, const std::string& file) {
  const toml::table& mats = *c.table(c.root(), "materials", "", true);
  if (mats.empty())
    c.fail(&mats, "materials", "no materials defined (allowed: at least one [materials.NAME] table)");
  std::vector<std::pair<const toml::key*, const toml::node*>> entries;
  for (auto&& [key, node] : mats) entries.emplace_back(&key, &node);
  std::stable_sort(entries.begin(), entries.end(), [&](const auto& a, const auto& b) {
    return written_at(*a.first, file) < written_at(*b.first, file);
  });
  std::vector<MaterialSpec> out;
  for (const auto& [key, node] : entries) {
    const std::string name(key->str());
    const std::string p = "materials." + name;
    const toml::table* t = node->as_table();
    if (!t) c.fail(node, p, show(*node) + " is " + kind(*node) + ", expected a table ([" + p + "])");
    out.push_back(read_material(c, name, *t));
  }
  return out;
}

int material_index(const TomlReader& c, const toml::table& t, const std::string& path,
                   const std::vector<MaterialSpec>& materials) {
  const std::string name = c.string(t, "material", path, std::nullopt);
  Names names;
  for (std::size_t i = 0; i < materials.size(); ++i) {
    if (materials[i].name == name) return static_cast<int>(i);
    names.push_back(materials[i].name);
  }
  c.fail(t.get("material"), join(path, "material"),
         show(*t.get("material")) + " is not a defined material (allowed: " + list(names) + ")");
}

}  // namespace firn
