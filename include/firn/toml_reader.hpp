// The TOML layer of the scene reader: parsing a document, applying --set overrides to it, and
// reading typed values out of it with errors that point at the offending line.
//
// Every value is read through one small set of typed getters (number, integer, choice, vector,
// ...) that know the key's dotted path, so every error can name the file, the line, the key, the
// value found and what is allowed, without repeating that logic per key. Every error is a
// SceneError (scene.hpp).
//
// --set overrides are applied to the parsed document before it is read. Their values are parsed
// by toml++ with the source path "--set KEY"; that source travels with the nodes, so any later
// error about such a node names the override instead of a line of the file.
#pragma once

#include "firn/range.hpp"
#include "firn/scene.hpp"

#include <toml++/toml.h>

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace firn {

// --- the document -----------------------------------------------------------------------------

/// Parses TOML text; a syntax error is a SceneError "FILE:LINE:COL: TOML syntax error: ...".
toml::table parse_document(const std::string& text, const std::string& file);

/// Sets one --set "KEY=VALUE" (VALUE a TOML value) into the document. A numeric component of KEY
/// indexes an existing array (bodies.0.upper); missing tables on the way are created, missing
/// array elements are not. A bad override is a SceneError "FILE: --set KEY: problem".
void apply_override(toml::table& doc, const std::string& override, const std::string& file);

// --- text for messages ------------------------------------------------------------------------

/// The dotted path of `key` below `path` ("domain" + "dim" -> "domain.dim"; "" + "time" -> "time").
std::string join(const std::string& path, std::string_view key);

/// "a, b, c": the allowed names in a message.
std::string list(const std::vector<std::string>& names);

/// About ten significant digits, for computed values such as a cell count of 33.3333333.
std::string format_approx(double x);

/// The kind of a value, with its article: "a string", "an integer", "a table", ...
const char* kind(const toml::node& n);

/// The value as a user would write it, short enough for a one-line message.
std::string show(const toml::node& n);

// --- reading values ---------------------------------------------------------------------------

/// Reads values out of the document with their dotted paths and throws SceneErrors that point
/// at the offending node: "FILE:LINE:COL: PATH: problem", or "FILE: --set KEY: ..." when the
/// node came from an override.
///
/// Every getter takes the table `t`, the `key` in it and the dotted `path` of `t` (for messages);
/// `dflt` is the value when the key is absent, and std::nullopt makes the key required.
class TomlReader {
 public:
  /// `file` names the document in messages; `root` must outlive the reader.
  TomlReader(std::string file, const toml::table& root);

  const toml::table& root() const { return root_; }
  /// The node at a dotted path from the root ("domain.cell_size"), or nullptr.
  const toml::node* at(std::string_view path) const { return root_.at_path(path).node(); }

  /// Throws the SceneError for `problem` about the node `at` (nullptr or the root: no line).
  [[noreturn]] void fail(const toml::node* at, const std::string& path, const std::string& problem) const;

  /// Among the nodes an error depends on, the one to point at: one set by an override if any
  /// (the override is then the likely cause), else the first that exists.
  const toml::node* blame(std::initializer_list<const toml::node*> nodes) const;

  /// Every key of t must be one of `allowed`; `problem` says what another key is.
  void check_keys(const toml::table& t, const std::string& path, const std::vector<std::string>& allowed,
                  const std::string& problem = "unknown key") const;

  /// t[key], or nullptr when absent; a missing required key is an error.
  const toml::node* lookup(const toml::table& t, std::string_view key, const std::string& path,
                           bool required) const;

  /// A sub-table, or nullptr when absent and not required.
  const toml::table* table(const toml::table& t, std::string_view key, const std::string& path,
                           bool required) const;

  /// A number (integer or float) within `range`.
  double number(const toml::table& t, std::string_view key, const std::string& path,
                std::optional<double> dflt, const Range& range) const;

  /// An integer within `range` (a float such as 10.0 is not accepted: counts are integers).
  std::int64_t integer(const toml::table& t, std::string_view key, const std::string& path,
                       std::optional<std::int64_t> dflt, const Range& range) const;

  /// An integer that must also fit an `int`.
  int small_integer(const toml::table& t, std::string_view key, const std::string& path,
                    std::optional<int> dflt, const Range& range) const;

  bool boolean(const toml::table& t, std::string_view key, const std::string& path, bool dflt) const;

  std::string string(const toml::table& t, std::string_view key, const std::string& path,
                     std::optional<std::string> dflt) const;

  /// The index in `names` of a string value.
  std::size_t one_of(const toml::table& t, std::string_view key, const std::string& path,
                     const std::vector<std::string>& names, std::optional<std::size_t> dflt) const;

  /// An enum value spelled as its to_string() name, one of `options`.
  template <class E>
  E choice(const toml::table& t, std::string_view key, const std::string& path,
           std::initializer_list<E> options, std::optional<E> dflt) const {
    const std::vector<E> values(options);
    std::vector<std::string> names;
    for (E e : values) names.push_back(to_string(e));
    std::optional<std::size_t> dflt_index;
    if (dflt) dflt_index = std::find(values.begin(), values.end(), *dflt) - values.begin();
    return values[one_of(t, key, path, names, dflt_index)];
  }

  /// An array of exactly `dim` finite numbers (one per axis); unused axes are 0.
  std::array<double, 3> vector(const toml::table& t, std::string_view key, const std::string& path,
                               int dim, std::optional<std::array<double, 3>> dflt) const;

 private:
  [[noreturn]] void fail(const toml::source_region* src, const std::string& path,
                         const std::string& problem) const;

  std::string file_;
  const toml::table& root_;
};

}  // namespace firn
