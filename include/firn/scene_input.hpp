// The scene as it comes in, before and around the TOML parser: reading the scene file, the
// limits TOML text must keep before toml++ sees it, and --output's directory taken literally.
//
// The limits protect against toml++ 3.3.0's defects, which hostile or broken input reaches:
// a dotted key or table header of 50,000 parts overflows the stack inside toml++ (SIGSEGV), some
// invalid UTF-8 reaches an "unreachable" branch (undefined behaviour in any build), and a table
// header such as `[(` breaks an assumption of its parser (an assertion, or undefined behaviour
// where assertions become assumptions). Every scene file, parse_scene's text and every --set
// override is checked first (src/scene_input.cpp); each problem is a SceneError naming the file
// and line, or the override, and the limit.
#pragma once

#include "firn/scene.hpp"

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace firn {

/// A scene file's size limit. Real scenes are a few KB; every rank holds the text, and every
/// checkpoint and scene.toml stores it.
inline constexpr std::size_t max_scene_bytes = std::size_t{4} << 20;  // 4 MiB
/// A line's length limit (a --set override counts as one line).
inline constexpr std::size_t max_line_bytes = std::size_t{64} << 10;  // 64 KiB
/// Nesting limit: the parts of a table header, plus those of a dotted key, plus the arrays and
/// inline tables around a value (domain.faces.x_lower.boundary is 4 deep).
inline constexpr int max_nesting = 64;

/// A problem find_unsafe_text found: where (line and column, from 1, the column in bytes; 0 for
/// the whole text) and what, with the limit ("... (allowed: ...)").
struct UnsafeText {
  std::size_t line = 0, column = 0;
  std::string problem;
};

/// Checks TOML text for what toml++ 3.3.0 cannot be trusted with, before it is parsed: invalid
/// UTF-8 (the byte and its offset), control characters (but tab and line ends), a line longer
/// than max_line_bytes, keys, tables, arrays and inline tables nested deeper than max_nesting;
/// and, found by a cheap scan that knows strings and comments, the invalid TOML on which its
/// parser fails an assertion or reaches undefined behaviour: a table header whose key does not
/// start like one (`[(`), '}' where an array expects a value (`[}`), a date and 'T' without a
/// time (`1980-05-27Tt`), a non-ASCII character
/// outside strings and comments, or right after a backslash (and the blanks and line ends after
/// it) in a multi-line basic string. Conservative: the nesting scan may refuse a pathological
/// valid file, and a multi-line string whose line-ending backslash is followed by a non-ASCII
/// character is refused; nothing of the above passes. The size limit is the caller's (it words
/// it for a file or an override). Returns the first problem, or nothing.
std::optional<UnsafeText> find_unsafe_text(std::string_view text);

/// The byte offset of the first invalid UTF-8 sequence in `s`, or nothing.
std::optional<std::size_t> invalid_utf8_at(std::string_view s);

/// `s` with every byte that is not part of a valid UTF-8 sequence replaced by '?' (to show
/// input in a message).
std::string valid_utf8(std::string_view s);

/// Reads a scene file. A SceneError "PATH: ..." if it cannot be opened or read, is not a regular
/// file ("PATH: is a directory, not a scene file"; a FIFO is never opened for a blocking read) or
/// is larger than max_scene_bytes.
std::string read_scene_file(const std::string& path);

/// parse_scene, with output.directory set to `output_directory` exactly as given (--output DIR:
/// not parsed as TOML, so backslashes, quotes, tabs and any UTF-8 are part of the name), in
/// Scene::output and in Scene::text (escaped there). An empty directory, or one that is not
/// valid UTF-8 (scene.toml, TOML, could not record it), is a SceneError.
Scene parse_scene_with_output(const std::string& text, const std::string& file,
                              const std::vector<std::string>& overrides, const std::string& output_directory);

}  // namespace firn
