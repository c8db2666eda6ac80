// Allowed values of a number: an interval, open or closed at each end. Used by the scene reader
// and by each material model to declare its parameters' ranges. No toml++ here: the material
// headers include it.
#pragma once

#include <charconv>
#include <cmath>
#include <limits>
#include <string>
#include <string_view>

namespace firn {

/// Shortest text that reads back as the same double: 0.1, not 0.10000000000000001.
inline std::string format_number(double x) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

/// Infinite and NaN values are never allowed (TOML can spell them, no scene means them).
struct Range {
  static constexpr double inf = std::numeric_limits<double>::infinity();
  double lo = -inf, hi = inf;
  bool lo_closed = true, hi_closed = true;

  bool contains(double x) const {
    if (!std::isfinite(x)) return false;
    return (lo_closed ? x >= lo : x > lo) && (hi_closed ? x <= hi : x < hi);
  }
  /// "0 < cfl <= 1", "density > 0", "any finite number".
  std::string describe(std::string_view name) const {
    const std::string n(name);
    const std::string lo_op = lo_closed ? " <= " : " < ", hi_op = hi_closed ? " <= " : " < ";
    if (lo == -inf && hi == inf) return "any finite number";
    if (hi == inf) return n + (lo_closed ? " >= " : " > ") + format_number(lo);
    if (lo == -inf) return n + hi_op + format_number(hi);
    return format_number(lo) + lo_op + n + hi_op + format_number(hi);
  }
};

inline Range positive() { return {0, Range::inf, false, true}; }
inline Range non_negative() { return {0, Range::inf, true, true}; }

}  // namespace firn
