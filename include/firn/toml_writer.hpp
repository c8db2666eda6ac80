// Writing a parsed TOML document back as TOML text: what a run stores as scene.toml when --set or
// --output changed the scene file, so that re-running that file repeats the run exactly.
//
// Firn's own serializer, not toml++'s formatter (which sorts tables by key, and whose 3.3.0
// number formatting converts an out-of-range float to an integer, undefined behaviour, on
// every float it prints). What it guarantees:
//   - every table's entries in the order they were written (written_order): for the materials
//     that is their index order (read_materials), so a re-run gives every material the same
//     index; entries made by --set follow the file's, in key order;
//   - numbers exact: a float as the shortest of %.15g, %.16g, %.17g that reads back to the same
//     bits (inf, -inf and nan as TOML spells them), always recognisable as a float ("2.0"); an
//     integer as an integer;
//   - strings as basic strings with TOML's escapes (\" \\ \b \t \n \f \r, \uXXXX for other
//     control characters); keys bare when they can be, quoted otherwise;
//   - a table's plain values first, then its tables as [a.b] sections and its arrays of tables
//     (arrays whose elements are all tables) as [[a.b]] sections, each in written order (a table
//     written inline in the file is a section too, so that it keeps its place among the
//     others); other arrays inline, one element per line when long (no line grows past the
//     parser's limit), tables inside them inline; dates and times in RFC 3339 form.
// parse_document(write_toml(doc, file)) == doc for every document (tests/scene_test.cpp).
#pragma once

#include <toml++/toml.h>

#include <string>
#include <utility>
#include <vector>

namespace firn {

/// One entry of a table: its key and its value.
using TomlEntry = std::pair<const toml::key*, const toml::node*>;

/// The entries of `t` in the order they were written in `file` (toml++ keeps a table's keys
/// sorted); entries from elsewhere (--set overrides, tables built in code) follow, in key order.
std::vector<TomlEntry> written_order(const toml::table& t, const std::string& file);

/// `doc` as TOML text (see the top of this file); `file` is the name the document was parsed
/// from, for written_order.
std::string write_toml(const toml::table& doc, const std::string& file);

}  // namespace firn
