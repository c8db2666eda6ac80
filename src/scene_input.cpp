// The checks TOML text passes before toml++ parses it, and reading the scene file (see
// scene_input.hpp).
#include "firn/scene_input.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <numeric>

namespace firn {

namespace {

/// The length of the UTF-8 sequence at s[i], or 0 if it is not a valid one (overlong forms,
/// surrogates and code points above U+10FFFF are invalid).
std::size_t utf8_length(std::string_view s, std::size_t i) {
  const auto at = [&](std::size_t k) { return i + k < s.size() ? static_cast<unsigned char>(s[i + k]) : 0u; };
  const auto cont = [&](std::size_t k) { return (at(k) & 0xC0u) == 0x80u; };
  const unsigned c = at(0);
  if (c < 0x80) return 1;
  if (c >= 0xC2 && c <= 0xDF) return cont(1) ? 2 : 0;
  if (c >= 0xE0 && c <= 0xEF) {
    const unsigned lo = c == 0xE0 ? 0xA0 : 0x80, hi = c == 0xED ? 0x9F : 0xBF;
    return at(1) >= lo && at(1) <= hi && cont(2) ? 3 : 0;
  }
  if (c >= 0xF0 && c <= 0xF4) {
    const unsigned lo = c == 0xF0 ? 0x90 : 0x80, hi = c == 0xF4 ? 0x8F : 0xBF;
    return at(1) >= lo && at(1) <= hi && cont(2) && cont(3) ? 4 : 0;
  }
  return 0;
}

std::string limit_text(std::size_t bytes) {
  return std::to_string(bytes) + " bytes";
}

bool bare_key_char(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
}

/// The character at s[i] as a message shows it: itself, or a name for a line end or the end.
std::string shown_char(std::string_view s, std::size_t i) {
  if (i >= s.size()) return "the end of the text";
  if (s[i] == '\n' || s[i] == '\r') return "the end of the line";
  return "'" + std::string(s.substr(i, std::max<std::size_t>(1, utf8_length(s, i)))) + "'";
}

/// The structural scan of find_unsafe_text: nesting depth and table-header starts. The text is
/// valid UTF-8 by now, so it can go byte by byte.
class NestingScan {
 public:
  explicit NestingScan(std::string_view text) : s_(text) {}

  std::optional<UnsafeText> run() {
    if (s_.substr(0, 3) == "\xEF\xBB\xBF") i_ = 3;  // a byte-order mark (toml++ skips it)
    while (i_ < s_.size()) {
      const char c = s_[i_];
      if (c == '\n') {
        new_line();
        ++i_;
        continue;
      }
      if (c == ' ' || c == '\t' || c == '\r') {
        ++i_;
        continue;
      }
      const bool statement_start = !line_has_code_ && open_.empty() && !in_header_;
      const bool array_value_next = array_value_next_;
      line_has_code_ = true;
      if (c != '#') array_value_next_ = false;
      switch (c) {
        case '#':
          skip_comment();
          continue;
        case '"':
        case '\'':
          if (auto p = skip_string(c)) return p;
          continue;
        case '[':
          if (statement_start) {
            if (auto p = table_header()) return p;
            continue;
          }
          if (auto p = open(c)) return p;
          array_value_next_ = true;
          break;
        case '{':
          if (auto p = open(c)) return p;
          break;
        case ']':
          if (in_header_) {
            in_header_ = false;
            header_depth_ = dots_ + 1 + (array_header_ ? 1 : 0);
            if (header_depth_ > max_nesting) return too_deep(header_depth_);
          } else if (!open_.empty()) {
            open_.pop_back();
          }
          dots_ = 0;
          break;
        case '}':
          // Where an array expects a value, toml++ 3.3.0 takes '}' for the start of one (an
          // assertion in its parse_value).
          if (array_value_next)
            return at(i_, "TOML syntax error: expected a value or ']' in the array, saw '}'");
          if (!open_.empty()) open_.pop_back();
          dots_ = 0;
          break;
        case '=': {
          const int depth = header_depth_ + open_depth() + dots_ + 1;
          if (depth > max_nesting) return too_deep(depth);
          pending_ = dots_ + 1;
          dots_ = 0;
          break;
        }
        case ',':
          dots_ = 0;
          pending_ = 0;
          array_value_next_ = !open_.empty() && open_.back().kind == '[';
          break;
        case '.':
          // A key's separator, or a number's decimal point (at most one between separators).
          ++dots_;
          if (dots_ >= max_nesting) return too_deep(header_depth_ + open_depth() + dots_ + 1, true);
          break;
        case 'T':
        case 't':
          // A date and 'T': toml++ 3.3.0 reads a time next, and assumes it starts with a digit (an
          // assertion in parse_time; found by the fuzzer with 1980-05-27Tt).
          if (after_date() && (i_ + 1 >= s_.size() || !is_digit(s_[i_ + 1])))
            return at(i_ + 1, "TOML syntax error: expected the time after '" + std::string(1, c) +
                                  "' in a date-time, saw " + shown_char(s_, i_ + 1));
          break;
        default:
          if ((is_digit(c) || c == '+' || c == '-') && token_start())
            if (auto p = value_lookahead()) return p;
          // toml++ 3.3.0 asks whether such a character is whitespace, and for most of U+00A1 to
          // U+0499 (é, ö, ...) and others that question reaches an "unreachable" branch:
          // undefined behaviour. Outside strings and comments it is invalid TOML anyway.
          if (static_cast<unsigned char>(c) >= 0x80)
            return at(i_, "TOML syntax error: " + shown_char(s_, i_) +
                              " outside a string or comment (allowed there: ASCII only)");
          break;
      }
      ++i_;
    }
    return std::nullopt;
  }

 private:
  int open_depth() const {
    return std::accumulate(open_.begin(), open_.end(), 0, [](int sum, const Open& o) { return sum + o.levels; });
  }

  UnsafeText at(std::size_t pos, std::string problem) const {
    return {line_, pos - line_start_ + 1, std::move(problem)};
  }

  static bool is_digit(char c) { return c >= '0' && c <= '9'; }

  /// Whether i_ starts a token (as a value starts after '=', '[' or ',' and blanks).
  bool token_start() const {
    return i_ == 0 || std::string_view(" \t\n\r=[{,").find(s_[i_ - 1]) != std::string_view::npos;
  }

  /// toml++ 3.3.0 tells a number, date or time (a value starting with a digit or a sign) by
  /// reading up to 127 characters ahead to the next value terminator (blank, line end, ']', '}',
  /// ',', '#'; past the blank of "YYYY-MM-DD HH:MM"), quotes included, asking of each whether it
  /// is whitespace: a non-ASCII one there is the undefined behaviour of run(), also where this
  /// scan would take it for the inside of a string (`0"é"`, invalid TOML).
  std::optional<UnsafeText> value_lookahead() const {
    const std::size_t end = std::min(s_.size(), i_ + 128);
    for (std::size_t j = i_; j < end; ++j) {
      const char c = s_[j];
      const auto terminator = [&](std::size_t k) {
        return std::string_view(" \t\n\r]},#").find(s_[k]) != std::string_view::npos;
      };
      if (terminator(j)) {
        const bool date_time_blank = c == ' ' && j == i_ + 10 && j + 1 < s_.size() && is_digit(s_[j + 1]);
        if (!date_time_blank) return std::nullopt;
        // One digit after the blank and then a terminator: toml++ reads on and assumes there is
        // more (an assertion in parse_value; found by the fuzzer with 0200-05-02 0).
        if (j + 2 < s_.size() && terminator(j + 2))
          return at(j + 1, "TOML syntax error: expected a time after the date, saw " + shown_char(s_, j + 1) +
                               " alone");
      } else if (static_cast<unsigned char>(c) >= 0x80) {
        return at(j, "TOML syntax error: " + shown_char(s_, j) + " outside a string or comment (allowed there: ASCII only)");
      }
    }
    return std::nullopt;
  }

  /// Whether YYYY-MM-DD ends just before i_.
  bool after_date() const {
    if (i_ < 10) return false;
    const std::string_view d = s_.substr(i_ - 10, 10);
    for (std::size_t k = 0; k < d.size(); ++k)
      if (k == 4 || k == 7 ? d[k] != '-' : !is_digit(d[k])) return false;
    return true;
  }

  /// `depth` levels reached (`at_least`: the scan stopped there, there may be more).
  UnsafeText too_deep(int depth, bool at_least = false) const {
    return at(i_, "keys, tables, arrays and inline tables nested " + std::string(at_least ? "at least " : "") +
                      std::to_string(depth) + " deep (allowed: at most " + std::to_string(max_nesting) +
                      " levels: table-header and dotted-key parts, arrays, inline tables)");
  }

  void new_line() {
    ++line_;
    line_start_ = i_ + 1;
    line_has_code_ = false;
    in_header_ = false;
    dots_ = 0;
    pending_ = 0;
  }

  void skip_comment() {
    while (i_ < s_.size() && s_[i_] != '\n') ++i_;
  }

  /// Skips a string starting at i_ (basic or literal, one-line or multi-line).
  std::optional<UnsafeText> skip_string(char quote) {
    const bool multi = s_.compare(i_, 3, std::string(3, quote)) == 0;
    i_ += multi ? 3 : 1;
    while (i_ < s_.size()) {
      const char c = s_[i_];
      if (c == '\\' && quote == '"' && multi) {
        // An escape, or a line-ending backslash and the blanks and line ends after it. toml++
        // 3.3.0 asks whether the first character after them is whitespace: for a non-ASCII one
        // that is undefined behaviour (see run()), so it is refused here.
        std::size_t j = i_ + 1;
        while (j < s_.size() && (s_[j] == ' ' || s_[j] == '\t' || s_[j] == '\r' || s_[j] == '\n')) {
          if (s_[j] == '\n') new_line_in_string(j);
          ++j;
        }
        if (j < s_.size() && static_cast<unsigned char>(s_[j]) >= 0x80)
          return at(j, "TOML syntax error: " + shown_char(s_, j) + " after a backslash in a multi-line string "
                       "(allowed: an escape such as \\n, or a line-ending backslash followed by an ASCII character)");
        i_ = j > i_ + 1 ? j : j + 1;  // after the blanks, or after the escaped character
        continue;
      }
      if (c == '\\' && quote == '"') {
        i_ += i_ + 1 < s_.size() && s_[i_ + 1] != '\n' ? 2 : 1;
        continue;
      }
      if (c == '\n') {
        if (!multi) return std::nullopt;  // an unterminated string: toml++ reports it
        new_line_in_string(i_);
        ++i_;
        continue;
      }
      if (c == quote) {
        if (!multi) {
          ++i_;
          return std::nullopt;
        }
        std::size_t run = 0;
        while (i_ + run < s_.size() && s_[i_ + run] == quote) ++run;
        if (run >= 3) {
          i_ += std::min<std::size_t>(run, 5);  // up to two quotes may precede the closing three
          return std::nullopt;
        }
        i_ += run;
        continue;
      }
      ++i_;
    }
    return std::nullopt;
  }

  /// A line end at `pos` inside a string.
  void new_line_in_string(std::size_t pos) {
    ++line_;
    line_start_ = pos + 1;
  }

  /// `[` at the start of a statement: a [table] or [[array]] header. toml++ expects its key to
  /// start with a bare-key character or a quote (an assertion in its parser), so anything else
  /// is refused here with a syntax error of its own.
  std::optional<UnsafeText> table_header() {
    std::size_t j = i_ + 1;
    const auto skip_blanks = [&] {
      const std::size_t from = j;
      while (j < s_.size() && (s_[j] == ' ' || s_[j] == '\t')) ++j;
      return j > from;
    };
    const bool blanks = skip_blanks();
    array_header_ = false;
    if (j < s_.size() && s_[j] == '[') {
      if (blanks) {  // "[ [": toml++ refuses it before reading a key
        i_ = j + 1;
        return std::nullopt;
      }
      array_header_ = true;
      ++j;
      skip_blanks();
    }
    if (j < s_.size() && s_[j] != ']' && !bare_key_char(s_[j]) && s_[j] != '"' && s_[j] != '\'')
      return at(j, "TOML syntax error: expected a key in the table header, saw " + shown_char(s_, j) +
                       " (allowed: a bare key A-Za-z0-9_- or a quoted key)");
    if (j >= s_.size()) return at(j, "TOML syntax error: the table header has no key");
    in_header_ = true;
    header_depth_ = 0;
    dots_ = 0;
    pending_ = 0;
    i_ = j;
    return std::nullopt;
  }

  /// `[` (an array) or `{` (an inline table) in a value: one level more, or as many as the parts
  /// of the key it is the value of.
  std::optional<UnsafeText> open(char kind) {
    open_.push_back({kind, pending_ > 0 ? pending_ : 1});
    pending_ = 0;
    dots_ = 0;
    const int depth = header_depth_ + open_depth();
    if (depth > max_nesting) return too_deep(depth);
    return std::nullopt;
  }

  std::string_view s_;
  std::size_t i_ = 0, line_ = 1, line_start_ = 0;
  bool line_has_code_ = false, in_header_ = false, array_header_ = false;
  bool array_value_next_ = false;  // after an array's '[' or ',' (blanks, line ends, comments aside)
  int header_depth_ = 0;  // the current [table] header's parts
  int dots_ = 0;          // dots since the last separator (= , [ ] { } line end)
  int pending_ = 0;       // the parts of the key whose '=' was just seen
  struct Open {
    char kind;   // '[' or '{'
    int levels;  // the levels it adds
  };
  std::vector<Open> open_;  // the open arrays and inline tables, innermost last
};

}  // namespace

std::optional<std::size_t> invalid_utf8_at(std::string_view s) {
  for (std::size_t i = 0; i < s.size();) {
    const std::size_t n = utf8_length(s, i);
    if (n == 0) return i;
    i += n;
  }
  return std::nullopt;
}

std::string valid_utf8(std::string_view s) {
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    const std::size_t n = utf8_length(s, i);
    out += n == 0 ? std::string_view("?") : s.substr(i, n);
    i += n == 0 ? 1 : n;
  }
  return out;
}

std::optional<UnsafeText> find_unsafe_text(std::string_view text) {
  // Invalid UTF-8, control characters and line lengths first: the structural scan relies on the
  // text being UTF-8.
  std::size_t line = 1, line_start = 0;
  for (std::size_t i = 0; i <= text.size();) {
    if (i == text.size() || text[i] == '\n') {
      if (i - line_start > max_line_bytes)
        return UnsafeText{line, 1, "line " + std::to_string(line) + " is " + limit_text(i - line_start) +
                                       " long (allowed: at most " + limit_text(max_line_bytes) + " per line)"};
      ++line;
      line_start = ++i;
      continue;
    }
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if ((c < 0x20 && c != '\t' && c != '\r') || c == 0x7F) {
      // Nowhere allowed in TOML (in strings only escaped); toml++ 3.3.0 trips over some of them
      // in values (an assertion in parse_time on a NUL in a date-time, found by the fuzzer).
      char code[8];
      std::snprintf(code, sizeof code, "U+%04X", static_cast<unsigned>(c));
      return UnsafeText{line, i - line_start + 1,
                        std::string("TOML syntax error: control character ") + code +
                            " (allowed: tab and line ends; in a string, an escape such as \\u" + (code + 2) + ")"};
    }
    const std::size_t n = utf8_length(text, i);
    if (n == 0) {
      char byte[8];
      std::snprintf(byte, sizeof byte, "0x%02X", static_cast<unsigned>(static_cast<unsigned char>(text[i])));
      return UnsafeText{line, i - line_start + 1,
                        std::string("invalid UTF-8: byte ") + byte + " at byte offset " + std::to_string(i) +
                            " (allowed: UTF-8 text)"};
    }
    i += n;
  }
  return NestingScan(text).run();
}

std::string read_scene_file(const std::string& path) {
  const auto fail = [&](const std::string& problem) -> SceneError { return SceneError(path + ": " + problem); };
  const auto not_regular = [&](mode_t mode) {
    const char* what = S_ISDIR(mode)    ? "a directory"
                       : S_ISFIFO(mode) ? "a FIFO (named pipe)"
                       : S_ISCHR(mode)  ? "a character device"
                       : S_ISBLK(mode)  ? "a block device"
                       : S_ISSOCK(mode) ? "a socket"
                                        : "a special file";
    return fail(std::string("is ") + what + ", not a scene file (allowed: a regular file)");
  };
  const auto too_large = [&](std::size_t bytes) {
    return fail("the scene file is " + limit_text(bytes) + ", too large (allowed: at most " +
                limit_text(max_scene_bytes) + ", 4 MiB)");
  };
  // stat first, so that nothing but a regular file is ever opened (opening a device can have
  // effects; a FIFO would block until a writer came); then open without blocking and check again.
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) throw not_regular(st.st_mode);
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) throw fail(std::string("cannot read scene file (") + std::strerror(errno) + ")");
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  if (::fstat(fd, &st) != 0) throw fail(std::string("cannot read scene file (") + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw not_regular(st.st_mode);
  if (static_cast<std::size_t>(st.st_size) > max_scene_bytes) throw too_large(static_cast<std::size_t>(st.st_size));
  std::string text;
  char buffer[1 << 16];
  for (;;) {
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw fail(std::string("cannot read scene file (") + std::strerror(errno) + ")");
    if (n == 0) break;
    text.append(buffer, static_cast<std::size_t>(n));
    if (text.size() > max_scene_bytes) throw too_large(text.size());  // it grew since fstat
  }
  return text;
}

}  // namespace firn
