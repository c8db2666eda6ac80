// Firn's TOML serializer (see toml_writer.hpp): a parsed document back as text, tables in the
// order they were written, numbers exact. toml++'s formatter is never used.
#include "firn/toml_writer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string_view>

namespace firn {

namespace {

/// Where an entry was written: entries from `file` first, in file order; the others after them.
std::pair<int, toml::source_position> written_at(const toml::key& key, const std::string& file) {
  const toml::source_region& r = key.source();
  if (r.begin.line > 0 && r.path && *r.path == file) return {0, r.begin};
  return {1, {}};
}

bool is_bare_key(std::string_view k) {
  return !k.empty() && std::all_of(k.begin(), k.end(), [](unsigned char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

/// A TOML basic string: quotes, backslashes and control characters escaped; other bytes (UTF-8)
/// as they are.
void put_string(std::string& out, std::string_view s) {
  out += '"';
  for (const char ch : s) {
    const unsigned char c = static_cast<unsigned char>(ch);
    switch (ch) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\t': out += "\\t"; break;
      case '\n': out += "\\n"; break;
      case '\f': out += "\\f"; break;
      case '\r': out += "\\r"; break;
      default:
        if (c < 0x20 || c == 0x7f) {
          char esc[8];
          std::snprintf(esc, sizeof esc, "\\u%04X", static_cast<unsigned>(c));
          out += esc;
        } else {
          out += ch;
        }
    }
  }
  out += '"';
}

void put_key(std::string& out, std::string_view k) {
  if (is_bare_key(k))
    out += k;
  else
    put_string(out, k);
}

/// The shortest of %.15g, %.16g, %.17g that reads back to the same bits (%.17g always does),
/// with ".0" added when it would otherwise read as an integer.
void put_float(std::string& out, double x) {
  if (std::isnan(x)) {
    out += "nan";
    return;
  }
  if (std::isinf(x)) {
    out += x > 0 ? "inf" : "-inf";
    return;
  }
  char text[40];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(text, sizeof text, "%.*g", digits, x);
    const double back = std::strtod(text, nullptr);
    if (std::memcmp(&back, &x, sizeof x) == 0) break;
  }
  out += text;
  if (std::strpbrk(text, ".e") == nullptr) out += ".0";
}

void put_two(std::string& out, unsigned v) {
  out += static_cast<char>('0' + v / 10 % 10);
  out += static_cast<char>('0' + v % 10);
}

void put_date(std::string& out, const toml::date& d) {
  char text[16];
  std::snprintf(text, sizeof text, "%04u-", static_cast<unsigned>(d.year));
  out += text;
  put_two(out, d.month);
  out += '-';
  put_two(out, d.day);
}

void put_time(std::string& out, const toml::time& t) {
  put_two(out, t.hour);
  out += ':';
  put_two(out, t.minute);
  out += ':';
  put_two(out, t.second);
  if (t.nanosecond != 0) {
    char text[16];
    std::snprintf(text, sizeof text, ".%09u", static_cast<unsigned>(t.nanosecond));
    std::string frac = text;
    frac.erase(frac.find_last_not_of('0') + 1);
    out += frac;
  }
}

void put_date_time(std::string& out, const toml::date_time& dt) {
  put_date(out, dt.date);
  out += 'T';
  put_time(out, dt.time);
  if (!dt.offset) return;
  const int minutes = dt.offset->minutes;
  if (minutes == 0) {
    out += 'Z';
    return;
  }
  out += minutes < 0 ? '-' : '+';
  put_two(out, static_cast<unsigned>(std::abs(minutes) / 60));
  out += ':';
  put_two(out, static_cast<unsigned>(std::abs(minutes) % 60));
}

class Writer {
 public:
  explicit Writer(const std::string& file) : file_(file) {}

  /// A table's own key = value lines, then its sections: [path.key] for a table, [[path.key]]
  /// for each element of an array of tables. `path` is the table's header text ("" for the
  /// root). The header is left out for a table that holds nothing but sections (they create it),
  /// never for an empty table or an element of an array of tables.
  void section(const toml::table& t, const std::string& path, bool array_element) {
    const std::vector<TomlEntry> entries = written_order(t, file_);
    const bool has_plain = std::any_of(entries.begin(), entries.end(), [](const TomlEntry& e) {
      return !is_section(*e.second);
    });
    if (!path.empty() && (array_element || has_plain || entries.empty())) {
      if (!out_.empty()) out_ += '\n';
      out_ += array_element ? "[[" + path + "]]\n" : "[" + path + "]\n";
    }
    for (const auto& [key, node] : entries) {
      if (is_section(*node)) continue;
      put_key(out_, key->str());
      out_ += " = ";
      value(*node);
      out_ += '\n';
    }
    for (const auto& [key, node] : entries) {
      if (!is_section(*node)) continue;
      std::string sub = path;
      if (!sub.empty()) sub += '.';
      put_key(sub, key->str());
      if (const toml::table* child = node->as_table()) {
        section(*child, sub, false);
      } else {
        for (const toml::node& element : *node->as_array()) section(*element.as_table(), sub, true);
      }
    }
  }

  std::string take() { return std::move(out_); }

 private:
  /// Written as a section: a table (also one written inline in the file: as a plain value it
  /// would move before the table's sections, and the materials would change their order), or a
  /// non-empty array of tables only.
  static bool is_section(const toml::node& n) {
    if (n.is_table()) return true;
    const toml::array* a = n.as_array();
    return a && !a->empty() && std::all_of(a->begin(), a->end(), [](const toml::node& e) { return e.is_table(); });
  }

  /// A value on one line: scalars, arrays and (inline) tables.
  void value(const toml::node& n) {
    if (const auto* s = n.as_string()) {
      put_string(out_, s->get());
    } else if (const auto* i = n.as_integer()) {
      out_ += std::to_string(i->get());
    } else if (const auto* f = n.as_floating_point()) {
      put_float(out_, f->get());
    } else if (const auto* b = n.as_boolean()) {
      out_ += b->get() ? "true" : "false";
    } else if (const auto* d = n.as_date()) {
      put_date(out_, d->get());
    } else if (const auto* t = n.as_time()) {
      put_time(out_, t->get());
    } else if (const auto* dt = n.as_date_time()) {
      put_date_time(out_, dt->get());
    } else if (const auto* a = n.as_array()) {
      // A long array one element per line (not in an inline table, which must stay on one
      // line), so that no line grows past the parser's line-length limit.
      const bool multi_line = a->size() > max_array_on_one_line && inline_tables_ == 0;
      ++arrays_;
      out_ += '[';
      for (std::size_t e = 0; e < a->size(); ++e) {
        if (multi_line)
          out_ += "\n" + std::string(2 * arrays_, ' ');
        else if (e)
          out_ += ", ";
        value(*a->get(e));
        if (multi_line) out_ += ',';
      }
      --arrays_;
      if (multi_line) out_ += "\n" + std::string(2 * arrays_, ' ');
      out_ += ']';
    } else if (const auto* tbl = n.as_table()) {
      const std::vector<TomlEntry> entries = written_order(*tbl, file_);
      ++inline_tables_;
      out_ += '{';
      for (std::size_t e = 0; e < entries.size(); ++e) {
        out_ += e ? ", " : " ";
        put_key(out_, entries[e].first->str());
        out_ += " = ";
        value(*entries[e].second);
      }
      out_ += entries.empty() ? "}" : " }";
      --inline_tables_;
    }
  }

  static constexpr std::size_t max_array_on_one_line = 8;

  const std::string& file_;
  std::string out_;
  int arrays_ = 0, inline_tables_ = 0;  // around the value being written
};

}  // namespace

std::vector<TomlEntry> written_order(const toml::table& t, const std::string& file) {
  std::vector<TomlEntry> entries;
  for (auto&& [key, node] : t) entries.emplace_back(&key, &node);
  std::stable_sort(entries.begin(), entries.end(), [&](const TomlEntry& a, const TomlEntry& b) {
    return written_at(*a.first, file) < written_at(*b.first, file);
  });
  return entries;
}

std::string write_toml(const toml::table& doc, const std::string& file) {
  Writer w(file);
  w.section(doc, "", false);
  return w.take();
}

}  // namespace firn
