// The TOML layer of the scene reader (see toml_reader.hpp): text for messages, TomlReader's typed
// getters and their errors, --set overrides and the parsing of the document.
#include "firn/toml_reader.hpp"

#include "firn/scene_input.hpp"

#include <algorithm>
#include <cctype>
#include <climits>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <utility>

namespace firn {

namespace {

using Names = std::vector<std::string>;

std::optional<double> as_number(const toml::node& n) {
  if (const auto* i = n.as_integer()) return static_cast<double>(i->get());
  if (const auto* f = n.as_floating_point()) return f->get();
  return std::nullopt;
}

// --- --set overrides: the pieces of apply_override ------------------------------------------

[[noreturn]] void override_error(const std::string& file, const std::string& label,
                                 const std::string& problem) {
  throw SceneError(file + ": " + label + ": " + problem);
}

std::string trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string_view::npos) return {};
  return std::string(s.substr(b, s.find_last_not_of(" \t") - b + 1));
}

std::vector<std::string> split_key(const std::string& key) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  for (;;) {
    const std::size_t dot = key.find('.', start);
    parts.push_back(trim(key.substr(start, dot == std::string::npos ? std::string::npos : dot - start)));
    if (dot == std::string::npos) return parts;
    start = dot + 1;
  }
}

/// "--set KEY" as messages name an override; a very long KEY is cut short (on a character
/// boundary), bytes that are not UTF-8 are shown as '?'.
std::string override_label(const std::string& key) {
  constexpr std::size_t max_shown = 60;
  if (key.size() <= max_shown + 20) return "--set " + valid_utf8(key);
  std::size_t cut = max_shown;
  while (cut > 0 && (static_cast<unsigned char>(key[cut]) & 0xC0u) == 0x80u) --cut;
  return "--set " + valid_utf8(key.substr(0, cut)) + "... (" + std::to_string(key.size()) + " bytes)";
}

/// What toml++ must not be given (scene_input.hpp): the override as a whole (size, UTF-8), and
/// the number of parts of its key. `text` is the override as given.
void check_override_text(const std::string& text, const std::string& file, const std::string& label) {
  if (text.size() > max_line_bytes)
    override_error(file, label, "the override is " + std::to_string(text.size()) + " bytes long (allowed: at most " +
                                    std::to_string(max_line_bytes) + " bytes)");
  if (const auto at = invalid_utf8_at(text)) {
    char byte[8];
    std::snprintf(byte, sizeof byte, "0x%02X", static_cast<unsigned>(static_cast<unsigned char>(text[*at])));
    override_error(file, label, std::string("invalid UTF-8: byte ") + byte + " at byte offset " + std::to_string(*at) +
                                    " of the override (allowed: UTF-8 text)");
  }
}

std::optional<std::size_t> as_index(const std::string& s) {
  if (s.empty() || s.size() > 9 || !std::all_of(s.begin(), s.end(), [](unsigned char ch) { return std::isdigit(ch) != 0; })) return std::nullopt;
  return static_cast<std::size_t>(std::stoul(s));
}

std::string quoted_key(const std::string& k) {
  std::string out = "\"";
  for (char ch : k) {
    if (ch == '"' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "\"";
}

/// Parses `keys = VALUE` (keys dotted, may be several) with source path `label`, and returns the
/// node of the first key, ready to move into the document. The parsed text must hold nothing but
/// that one chain of keys (a VALUE such as "1\nfoo = 2" would smuggle in other keys).
toml::table parse_override_value(const std::vector<std::string>& keys, const std::string& value,
                                 const std::string& file, const std::string& label) {
  std::string text;
  for (const auto& k : keys) text += (text.empty() ? "" : ".") + quoted_key(k);
  text += " = " + value + "\n";
  toml::table parsed;
  try {
    parsed = toml::parse(text, std::string_view(label));
  } catch (const toml::parse_error& e) {
    override_error(file, label, "cannot parse " + value + " as a TOML value (" +
                                    std::string(e.description()) + ")");
  }
  const toml::table* t = &parsed;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (t->size() != 1)
      override_error(file, label, "the value " + value + " must be a single TOML value");
    if (i + 1 < keys.size()) t = t->get(keys[i])->as_table();
  }
  return parsed;
}

}  // namespace

// --- text for messages ------------------------------------------------------------------------

std::string join(const std::string& path, std::string_view key) {
  return path.empty() ? std::string(key) : path + "." + std::string(key);
}

std::string list(const Names& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

std::string format_approx(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", x);
  return buf;
}

const char* kind(const toml::node& n) {
  switch (n.type()) {
    case toml::node_type::string: return "a string";
    case toml::node_type::integer: return "an integer";
    case toml::node_type::floating_point: return "a float";
    case toml::node_type::boolean: return "a boolean";
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return "a table";
    default: return "a date/time";
  }
}

std::string show(const toml::node& n) {
  std::string out;
  if (const auto* s = n.as_string()) {
    out = '"' + s->get() + '"';
  } else if (const auto* i = n.as_integer()) {
    out = std::to_string(i->get());
  } else if (const auto* f = n.as_floating_point()) {
    // Keep a float looking like one ("1000.0", as TOML writes it), so it is recognisable.
    out = format_number(f->get());
    if (out.find_first_of(".ein") == std::string::npos) out += ".0";
  } else if (const auto* b = n.as_boolean()) {
    out = b->get() ? "true" : "false";
  } else if (const auto* a = n.as_array()) {
    out = "[";
    for (std::size_t e = 0; e < a->size(); ++e) out += (e ? ", " : "") + show(*a->get(e));
    out += "]";
  } else if (n.is_table()) {
    out = "{...}";
  } else {
    std::ostringstream os;
    n.visit([&](const auto& v) { os << v; });
    out = os.str();
  }
  constexpr std::size_t max_len = 60;
  return out.size() > max_len ? out.substr(0, max_len) + "..." : out;
}

// --- TomlReader -------------------------------------------------------------------------------

TomlReader::TomlReader(std::string file, const toml::table& root)
    : file_(std::move(file)), root_(root) {}

void TomlReader::fail(const toml::source_region* src, const std::string& path,
                      const std::string& problem) const {
  std::string where = file_;
  bool show_path = !path.empty();
  if (src && src->path && *src->path != file_) {
    // From a --set override: there is no line to point at; name the override instead
    // (and the key only if it is not the override's own key).
    const std::string& label = *src->path;  // "--set KEY"
    where += ": " + label;
    show_path = show_path && label != "--set " + path;
  } else if (src && src->begin.line > 0) {
    where += ":" + std::to_string(src->begin.line) + ":" + std::to_string(src->begin.column);
  }
  throw SceneError(where + ": " + (show_path ? path + ": " : "") + problem);
}

void TomlReader::fail(const toml::node* at, const std::string& path,
                      const std::string& problem) const {
  // The root table's region (1:1) says nothing useful; report it without a line.
  fail(at && at != &root_ ? &at->source() : nullptr, path, problem);
}

const toml::node* TomlReader::blame(std::initializer_list<const toml::node*> nodes) const {
  for (const toml::node* n : nodes)
    if (n && n->source().path && *n->source().path != file_) return n;
  for (const toml::node* n : nodes)
    if (n) return n;
  return nullptr;
}

void TomlReader::check_keys(const toml::table& t, const std::string& path, const Names& allowed,
                            const std::string& problem) const {
  for (auto&& [key, node] : t) {
    if (std::find(allowed.begin(), allowed.end(), key.str()) != allowed.end()) continue;
    // Point at the key itself (as written in the file); keys made by --set have no region.
    const toml::source_region* src = key.source().begin.line > 0 ? &key.source() : &node.source();
    fail(src, join(path, key.str()), problem + " (allowed: " + list(allowed) + ")");
  }
}

const toml::node* TomlReader::lookup(const toml::table& t, std::string_view key,
                                     const std::string& path, bool required) const {
  const toml::node* n = t.get(key);
  if (!n && required) fail(&t, join(path, key), "missing required key");
  return n;
}

const toml::table* TomlReader::table(const toml::table& t, std::string_view key,
                                     const std::string& path, bool required) const {
  const toml::node* n = lookup(t, key, path, required);
  if (!n) return nullptr;
  if (const auto* tbl = n->as_table()) return tbl;
  const std::string p = join(path, key);
  fail(n, p, show(*n) + " is " + kind(*n) + ", expected a table ([" + p + "])");
}

double TomlReader::number(const toml::table& t, std::string_view key, const std::string& path,
                          std::optional<double> dflt, const Range& range) const {
  const toml::node* n = lookup(t, key, path, !dflt);
  if (!n) return *dflt;
  const std::string p = join(path, key);
  const std::optional<double> x = as_number(*n);
  if (!x) fail(n, p, show(*n) + " is " + kind(*n) + ", expected a number (allowed: " +
                         range.describe(key) + ")");
  if (!range.contains(*x))
    fail(n, p, show(*n) + " is out of range (allowed: " + range.describe(key) + ")");
  return *x;
}

std::int64_t TomlReader::integer(const toml::table& t, std::string_view key,
                                 const std::string& path, std::optional<std::int64_t> dflt,
                                 const Range& range) const {
  const toml::node* n = lookup(t, key, path, !dflt);
  if (!n) return *dflt;
  const std::string p = join(path, key);
  const auto* i = n->as_integer();
  if (!i) fail(n, p, show(*n) + " is " + kind(*n) + ", expected an integer (allowed: " +
                         range.describe(key) + ")");
  if (!range.contains(static_cast<double>(i->get())))
    fail(n, p, show(*n) + " is out of range (allowed: " + range.describe(key) + ")");
  return i->get();
}

int TomlReader::small_integer(const toml::table& t, std::string_view key, const std::string& path,
                              std::optional<int> dflt, const Range& range) const {
  const std::int64_t v = integer(t, key, path, dflt, range);
  if (v > INT_MAX || v < INT_MIN)
    fail(t.get(key), join(path, key),
         std::to_string(v) + " is too large (allowed: at most " + std::to_string(INT_MAX) + ")");
  return static_cast<int>(v);
}

bool TomlReader::boolean(const toml::table& t, std::string_view key, const std::string& path,
                         bool dflt) const {
  const toml::node* n = lookup(t, key, path, false);
  if (!n) return dflt;
  if (const auto* b = n->as_boolean()) return b->get();
  fail(n, join(path, key), show(*n) + " is " + kind(*n) + ", expected a boolean (allowed: true, false)");
}

std::string TomlReader::string(const toml::table& t, std::string_view key, const std::string& path,
                               std::optional<std::string> dflt) const {
  const toml::node* n = lookup(t, key, path, !dflt);
  if (!n) return *dflt;
  if (const auto* s = n->as_string()) return s->get();
  fail(n, join(path, key), show(*n) + " is " + kind(*n) + ", expected a string");
}

std::size_t TomlReader::one_of(const toml::table& t, std::string_view key, const std::string& path,
                               const Names& names, std::optional<std::size_t> dflt) const {
  const toml::node* n = lookup(t, key, path, !dflt);
  if (!n) return *dflt;
  const std::string p = join(path, key);
  const auto* s = n->as_string();
  if (!s) fail(n, p, show(*n) + " is " + kind(*n) + ", expected a string (allowed: " + list(names) + ")");
  const auto it = std::find(names.begin(), names.end(), s->get());
  if (it == names.end())
    fail(n, p, show(*n) + " is not a valid " + std::string(key) + " (allowed: " + list(names) + ")");
  return static_cast<std::size_t>(it - names.begin());
}

std::array<double, 3> TomlReader::vector(const toml::table& t, std::string_view key,
                                         const std::string& path, int dim,
                                         std::optional<std::array<double, 3>> dflt) const {
  const toml::node* n = lookup(t, key, path, !dflt);
  if (!n) return *dflt;
  const std::string p = join(path, key);
  const auto* a = n->as_array();
  if (!a) fail(n, p, show(*n) + " is " + kind(*n) + ", expected an array of " + std::to_string(dim) +
                         " numbers");
  if (a->size() != static_cast<std::size_t>(dim))
    fail(n, p, show(*n) + " has " + std::to_string(a->size()) + " elements, expected " +
                   std::to_string(dim) + " (one per axis, dim = " + std::to_string(dim) + ")");
  std::array<double, 3> v{0, 0, 0};
  for (int d = 0; d < dim; ++d) {
    const toml::node& e = *a->get(static_cast<std::size_t>(d));
    const std::optional<double> x = as_number(e);
    if (!x || !std::isfinite(*x))
      fail(&e, p, "element " + std::to_string(d) + " is " + show(e) + " (" + kind(e) +
                      "), expected a finite number");
    v[static_cast<std::size_t>(d)] = *x;
  }
  return v;
}

// --- the document -----------------------------------------------------------------------------

void apply_override(toml::table& doc, const std::string& override, const std::string& file) {
  const std::size_t eq = override.find('=');
  const std::string key = trim(std::string_view(override).substr(0, eq));
  const std::string value = eq == std::string::npos ? "" : trim(std::string_view(override).substr(eq + 1));
  const std::string label = override_label(key);
  check_override_text(override, file, label);
  if (eq == std::string::npos) override_error(file, label, "expected KEY=VALUE (e.g. --set time.end=1.0)");
  if (key.empty()) override_error(file, override_label(override), "empty KEY in KEY=VALUE");
  const std::vector<std::string> parts = split_key(key);
  if (parts.size() > static_cast<std::size_t>(max_nesting))
    override_error(file, label, "the key has " + std::to_string(parts.size()) + " parts (allowed: at most " +
                                    std::to_string(max_nesting) + ")");
  if (std::any_of(parts.begin(), parts.end(), [](const auto& s) { return s.empty(); }))
    override_error(file, label, "empty component in the dotted key");
  if (value.empty()) override_error(file, label, "missing VALUE in KEY=VALUE");
  {
    // The whole key with the value, as toml++ would see it from the root: its nesting counts.
    std::string whole;
    for (const auto& p : parts) whole += (whole.empty() ? "" : ".") + quoted_key(p);
    if (const auto unsafe = find_unsafe_text(whole + " = " + value + "\n")) override_error(file, label, unsafe->problem);
  }

  toml::node* here = &doc;
  std::string walked;
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const std::string& part = parts[i];
    const bool last = i + 1 == parts.size();
    if (toml::array* arr = here->as_array()) {
      const std::optional<std::size_t> idx = as_index(part);
      if (!idx) override_error(file, label, walked + " is an array; \"" + part + "\" is not an index");
      if (*idx >= arr->size())
        override_error(file, label, "index " + part + " is out of range (" + walked + " has " +
                                        std::to_string(arr->size()) + " entries)");
      if (last) {
        toml::table parsed = parse_override_value({"v"}, value, file, label);
        arr->replace(arr->cbegin() + static_cast<std::ptrdiff_t>(*idx), std::move(*parsed.get("v")));
        return;
      }
      here = arr->get(*idx);
    } else if (toml::table* tbl = here->as_table()) {
      toml::node* child = tbl->get(part);
      if (!child && !last && as_index(parts[i + 1]))
        override_error(file, label, "index " + parts[i + 1] + " is out of range (" + join(walked, part) +
                                        " does not exist)");
      if (!child || last) {
        // Parse the rest of the path with the value, so created tables carry the override's name.
        const std::vector<std::string> rest(parts.begin() + static_cast<std::ptrdiff_t>(i), parts.end());
        toml::table parsed = parse_override_value(rest, value, file, label);
        tbl->insert_or_assign(part, std::move(*parsed.get(part)));
        return;
      }
      here = child;
    } else {
      override_error(file, label, walked + " is " + kind(*here) + " (" + show(*here) +
                                      "), it has no key \"" + part + "\"");
    }
    walked = join(walked, part);
  }
}

toml::table parse_document(const std::string& text, const std::string& file) {
  // toml++ 3.3.0 can be crashed by some input: what it must not see is refused first.
  if (text.size() > max_scene_bytes)
    throw SceneError(file + ": the scene is " + std::to_string(text.size()) + " bytes, too large (allowed: at most " +
                     std::to_string(max_scene_bytes) + " bytes, 4 MiB)");
  if (const auto unsafe = find_unsafe_text(text))
    throw SceneError(file + ":" + std::to_string(unsafe->line) + ":" + std::to_string(unsafe->column) + ": " +
                     unsafe->problem);
  try {
    return toml::parse(text, std::string_view(file));
  } catch (const toml::parse_error& e) {
    const auto& at = e.source().begin;
    throw SceneError(file + ":" + std::to_string(at.line) + ":" + std::to_string(at.column) +
                     ": TOML syntax error: " + std::string(e.description()));
  }
}

}  // namespace firn
