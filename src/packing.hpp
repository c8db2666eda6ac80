// Values packed into a byte string and read back in the same order: for broadcasting small
// structures from rank 0 (internal to firn_io and firn_core).
#pragma once

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace firn {

/// Byte packing for a broadcast from rank 0 (the Output's frame lists, a checkpoint's header) (all ranks run the same
/// binary, so the in-memory representation is the same everywhere).
class Packer {
 public:
  template <class T>
  void put(const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    bytes_.append(reinterpret_cast<const char*>(&value), sizeof value);
  }
  void put(const std::string& text) {
    put(std::uint64_t(text.size()));
    bytes_ += text;
  }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

class Unpacker {
 public:
  explicit Unpacker(const std::string& bytes) : bytes_(bytes) {}
  template <class T>
  T get() {
    static_assert(std::is_trivially_copyable_v<T>);
    T value;
    std::memcpy(&value, take(sizeof value), sizeof value);
    return value;
  }
  std::string get_string() {
    const std::size_t n = get<std::uint64_t>();
    return std::string(take(n), n);
  }

 private:
  const char* take(std::size_t n) {
    if (bytes_.size() - pos_ < n) throw std::logic_error("firn: truncated packed bytes");
    const char* p = bytes_.data() + pos_;
    pos_ += n;
    return p;
  }
  const std::string& bytes_;
  std::size_t pos_ = 0;
};

}  // namespace firn
