#include "facemvs/core/exif.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>

#include "facemvs/core/error.h"

namespace facemvs {
namespace {

constexpr uint16_t kMake = 0x010F, kModel = 0x0110, kExifIfd = 0x8769;
constexpr uint16_t kFocalLength = 0x920A, kFocalLength35mm = 0xA405;
constexpr uint16_t kAscii = 2, kShort = 3, kLong = 4, kRational = 5;

// A TIFF block (the Exif payload) with bounds-checked reads in its byte order.
class Tiff {
 public:
  Tiff(const uint8_t* data, size_t size) : d_(data), n_(size) {}
  bool Header(uint32_t* ifd0) {
    if (n_ < 8) return false;
    if (d_[0] == 'I' && d_[1] == 'I') {
      little_ = true;
    } else if (d_[0] == 'M' && d_[1] == 'M') {
      little_ = false;
    } else {
      return false;
    }
    uint16_t magic = 0;
    return U16(2, &magic) && magic == 42 && U32(4, ifd0);
  }
  bool U16(size_t at, uint16_t* v) const {
    if (at + 2 > n_) return false;
    *v = little_ ? d_[at] | d_[at + 1] << 8 : d_[at] << 8 | d_[at + 1];
    return true;
  }
  bool U32(size_t at, uint32_t* v) const {
    uint16_t a = 0, b = 0;
    if (!U16(at, &a) || !U16(at + 2, &b)) return false;
    *v = little_ ? (static_cast<uint32_t>(b) << 16 | a) : (static_cast<uint32_t>(a) << 16 | b);
    return true;
  }
  // Calls `f(tag, type, count, value_offset_position)` per entry of the IFD at `at`.
  template <typename F>
  bool Entries(uint32_t at, F f) const {
    uint16_t count = 0;
    if (!U16(at, &count)) return false;
    for (uint32_t k = 0; k < count; ++k) {
      const size_t e = at + 2 + 12 * static_cast<size_t>(k);
      uint16_t tag = 0, type = 0;
      uint32_t n = 0;
      if (!U16(e, &tag) || !U16(e + 2, &type) || !U32(e + 4, &n)) return false;
      f(tag, type, n, e + 8);
    }
    return true;
  }
  // The entry's value bytes: inline when they fit in 4, else at the offset stored there.
  bool ValueAt(uint16_t type, uint32_t count, size_t field, size_t* at) const {
    const size_t unit = type == kShort ? 2 : type == kLong ? 4 : type == kRational ? 8 : 1;
    if (count > n_ / unit) return false;
    if (unit * count <= 4) {
      // The entry's own field: an entry cut off by the end of the block holds none.
      if (field + unit * count > n_) return false;
      *at = field;
      return true;
    }
    uint32_t off = 0;
    if (!U32(field, &off) || off + unit * count > n_) return false;
    *at = off;
    return true;
  }
  double Number(uint16_t type, uint32_t count, size_t field) const {
    size_t at = 0;
    if (count < 1 || !ValueAt(type, count, field, &at)) return 0;
    if (type == kShort) {
      uint16_t v = 0;
      return U16(at, &v) ? v : 0;
    }
    if (type == kLong) {
      uint32_t v = 0;
      return U32(at, &v) ? v : 0;
    }
    if (type == kRational) {
      uint32_t num = 0, den = 0;
      if (!U32(at, &num) || !U32(at + 4, &den) || den == 0) return 0;
      return static_cast<double>(num) / den;
    }
    return 0;
  }
  std::string Text(uint16_t type, uint32_t count, size_t field) const {
    size_t at = 0;
    if (type != kAscii || !ValueAt(type, count, field, &at)) return "";
    std::string s(reinterpret_cast<const char*>(d_ + at), count);
    while (!s.empty() && (s.back() == '\0' || s.back() == ' ')) s.pop_back();
    return s.substr(0, s.find('\0'));
  }

 private:
  const uint8_t* d_;
  size_t n_;
  bool little_ = true;
};

ExifFocal ParseTiff(const uint8_t* data, size_t size) {
  ExifFocal f;
  Tiff t(data, size);
  uint32_t ifd0 = 0, exif = 0;
  if (!t.Header(&ifd0)) return f;
  t.Entries(ifd0, [&](uint16_t tag, uint16_t type, uint32_t n, size_t field) {
    if (tag == kMake) f.make = t.Text(type, n, field);
    if (tag == kModel) f.model = t.Text(type, n, field);
    if (tag == kExifIfd) exif = static_cast<uint32_t>(t.Number(type, n, field));
  });
  if (exif == 0 || exif == ifd0) return f;
  t.Entries(exif, [&](uint16_t tag, uint16_t type, uint32_t n, size_t field) {
    if (tag == kFocalLength) f.focal_mm = t.Number(type, n, field);
    if (tag == kFocalLength35mm) f.focal_35mm = t.Number(type, n, field);
  });
  if (!(f.focal_35mm > 0 && f.focal_35mm < 10000)) f.focal_35mm = 0;
  if (!(f.focal_mm > 0 && f.focal_mm < 10000)) f.focal_mm = 0;
  return f;
}

void Put16(std::vector<uint8_t>* b, uint16_t v) {
  b->push_back(v & 0xFF);
  b->push_back(v >> 8);
}
void Put32(std::vector<uint8_t>* b, uint32_t v) {
  Put16(b, v & 0xFFFF);
  Put16(b, v >> 16);
}

struct Entry {
  uint16_t tag, type;
  uint32_t count;
  std::vector<uint8_t> value;  // little-endian bytes
};

// One IFD at `at` (its data after its entries); returns its bytes.
std::vector<uint8_t> Ifd(const std::vector<Entry>& entries, uint32_t at) {
  std::vector<uint8_t> head, data;
  Put16(&head, static_cast<uint16_t>(entries.size()));
  const uint32_t data_at = at + 2 + 12 * static_cast<uint32_t>(entries.size()) + 4;
  for (const Entry& e : entries) {
    Put16(&head, e.tag);
    Put16(&head, e.type);
    Put32(&head, e.count);
    if (e.value.size() <= 4) {
      std::vector<uint8_t> v = e.value;
      v.resize(4, 0);
      head.insert(head.end(), v.begin(), v.end());
    } else {
      Put32(&head, data_at + static_cast<uint32_t>(data.size()));
      data.insert(data.end(), e.value.begin(), e.value.end());
      if (data.size() % 2) data.push_back(0);
    }
  }
  Put32(&head, 0);  // no next IFD
  head.insert(head.end(), data.begin(), data.end());
  return head;
}

Entry AsciiEntry(uint16_t tag, const std::string& s) {
  Entry e{tag, kAscii, static_cast<uint32_t>(s.size() + 1), {s.begin(), s.end()}};
  e.value.push_back(0);
  return e;
}

}  // namespace

double ExifFocal::FocalPixels(int width, int height) const {
  return focal_35mm * std::hypot(width, height) / std::hypot(36.0, 24.0);
}

ExifFocal ParseExifFocal(const std::vector<uint8_t>& j) {
  if (j.size() < 4 || j[0] != 0xFF || j[1] != 0xD8) return {};
  size_t at = 2;
  while (at + 4 <= j.size() && j[at] == 0xFF) {
    const uint8_t marker = j[at + 1];
    if (marker == 0xDA || marker == 0xD9) break;  // image data: no more metadata
    const size_t length = j[at + 2] << 8 | j[at + 3];
    if (length < 2 || at + 2 + length > j.size()) break;
    const uint8_t* body = j.data() + at + 4;
    const size_t body_size = length - 2;
    if (marker == 0xE1 && body_size > 6 && std::equal(body, body + 6, "Exif\0\0")) {
      return ParseTiff(body + 6, body_size - 6);
    }
    at += 2 + length;
  }
  return {};
}

ExifFocal ReadExifFocal(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return {};
  // The Exif block sits at the start (APP1 is at most 64 KiB).
  std::vector<uint8_t> head(256 * 1024);
  in.read(reinterpret_cast<char*>(head.data()), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  return ParseExifFocal(head);
}

std::vector<uint8_t> AddExifFocal(const std::vector<uint8_t>& jpeg, const ExifFocal& focal) {
  if (jpeg.size() < 4 || jpeg[0] != 0xFF || jpeg[1] != 0xD8) {
    ThrowError("AddExifFocal: the data is not a JPEG (no SOI marker).");
  }
  std::vector<Entry> exif;
  if (focal.focal_mm > 0) {
    Entry e{kFocalLength, kRational, 1, {}};
    Put32(&e.value, static_cast<uint32_t>(std::lround(focal.focal_mm * 1000)));
    Put32(&e.value, 1000);
    exif.push_back(e);
  }
  if (focal.focal_35mm > 0) {
    Entry e{kFocalLength35mm, kShort, 1, {}};
    Put16(&e.value, static_cast<uint16_t>(std::lround(std::min(focal.focal_35mm, 65535.0))));
    exif.push_back(e);
  }
  std::vector<Entry> ifd0;
  if (!focal.make.empty()) ifd0.push_back(AsciiEntry(kMake, focal.make));
  if (!focal.model.empty()) ifd0.push_back(AsciiEntry(kModel, focal.model));
  ifd0.push_back(Entry{kExifIfd, kLong, 1, {}});
  // IFD0 first (its size does not depend on the Exif IFD's offset's value), then the Exif IFD.
  const uint32_t ifd0_at = 8;
  std::vector<uint8_t> first = Ifd(ifd0, ifd0_at);
  const uint32_t exif_at = ifd0_at + static_cast<uint32_t>(first.size());
  ifd0.back().value.clear();
  Put32(&ifd0.back().value, exif_at);
  first = Ifd(ifd0, ifd0_at);
  std::vector<uint8_t> tiff = {'I', 'I', 42, 0};
  Put32(&tiff, ifd0_at);
  tiff.insert(tiff.end(), first.begin(), first.end());
  const std::vector<uint8_t> second = Ifd(exif, exif_at);
  tiff.insert(tiff.end(), second.begin(), second.end());

  std::vector<uint8_t> out = {0xFF, 0xD8, 0xFF, 0xE1};
  const size_t length = 2 + 6 + tiff.size();
  if (length > 0xFFFF) ThrowError("AddExifFocal: the Exif block is too long.");
  out.push_back(static_cast<uint8_t>(length >> 8));
  out.push_back(static_cast<uint8_t>(length & 0xFF));
  const char* id = "Exif\0\0";
  out.insert(out.end(), id, id + 6);
  out.insert(out.end(), tiff.begin(), tiff.end());
  out.insert(out.end(), jpeg.begin() + 2, jpeg.end());
  return out;
}

}  // namespace facemvs
