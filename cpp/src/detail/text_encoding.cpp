// SPDX-License-Identifier: MIT
// facecap_pcl (private): text encodings.
#include "detail/text_encoding.h"

namespace facecap_pcl {
namespace detail {

EncodingSniff sniff_encoding(std::string_view head) {
    auto byte = [&](std::size_t i) { return static_cast<unsigned char>(head[i]); };
    if (head.size() >= 3 && byte(0) == 0xEF && byte(1) == 0xBB && byte(2) == 0xBF) return {TextEncoding::kUtf8, 3};
    if (head.size() >= 2 && byte(0) == 0xFF && byte(1) == 0xFE) return {TextEncoding::kUtf16Le, 2};
    if (head.size() >= 2 && byte(0) == 0xFE && byte(1) == 0xFF) return {TextEncoding::kUtf16Be, 2};
    if (head.size() >= 2 && byte(0) != 0 && byte(0) < 0x80 && byte(1) == 0) return {TextEncoding::kUtf16Le, 0};
    if (head.size() >= 2 && byte(0) == 0 && byte(1) != 0 && byte(1) < 0x80) return {TextEncoding::kUtf16Be, 0};
    return {};
}

std::size_t find_invalid_utf8(std::string_view s) {
    const auto* p = reinterpret_cast<const unsigned char*>(s.data());
    const std::size_t n = s.size();
    std::size_t i = 0;
    while (i < n) {
        const unsigned char c = p[i];
        if (c < 0x80) {
            ++i;
            continue;
        }
        std::size_t len = 0;
        unsigned char lo = 0x80, hi = 0xBF;  // the range of the second byte
        if (c >= 0xC2 && c <= 0xDF)
            len = 2;
        else if (c >= 0xE0 && c <= 0xEF) {
            len = 3;
            if (c == 0xE0)
                lo = 0xA0;  // no overlong forms
            else if (c == 0xED)
                hi = 0x9F;  // no surrogates
        } else if (c >= 0xF0 && c <= 0xF4) {
            len = 4;
            if (c == 0xF0)
                lo = 0x90;
            else if (c == 0xF4)
                hi = 0x8F;  // not past U+10FFFF
        } else {
            return i;
        }
        if (i + len > n || p[i + 1] < lo || p[i + 1] > hi) return i;
        for (std::size_t k = 2; k < len; ++k)
            if ((p[i + k] & 0xC0) != 0x80) return i;
        i += len;
    }
    return std::string_view::npos;
}

void append_utf8(std::string& out, char32_t cp) {
    if (cp < 0x80) {
        out += static_cast<char>(cp);
    } else if (cp < 0x800) {
        out += static_cast<char>(0xC0 | (cp >> 6));
        out += static_cast<char>(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
        out += static_cast<char>(0xE0 | (cp >> 12));
        out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
        out += static_cast<char>(0x80 | (cp & 0x3F));
    } else {
        out += static_cast<char>(0xF0 | (cp >> 18));
        out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
        out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
        out += static_cast<char>(0x80 | (cp & 0x3F));
    }
}

std::size_t utf16_to_utf8(std::string_view raw, bool big_endian, std::string& out) {
    out.clear();
    const std::size_t n = raw.size();
    auto unit = [&](std::size_t i) -> char32_t {
        const auto a = static_cast<unsigned char>(raw[i]), b = static_cast<unsigned char>(raw[i + 1]);
        return big_endian ? (char32_t(a) << 8) | b : (char32_t(b) << 8) | a;
    };
    std::size_t i = 0;
    for (; i + 1 < n; i += 2) {
        const char32_t u = unit(i);
        if (u >= 0xDC00 && u <= 0xDFFF) return i;  // a low surrogate alone
        if (u >= 0xD800 && u <= 0xDBFF) {
            if (i + 3 >= n) return i;
            const char32_t v = unit(i + 2);
            if (v < 0xDC00 || v > 0xDFFF) return i;
            append_utf8(out, 0x10000 + ((u - 0xD800) << 10) + (v - 0xDC00));
            i += 2;
            continue;
        }
        append_utf8(out, u);
    }
    return i < n ? i : std::string_view::npos;
}

char32_t windows_1252_code_point(unsigned char byte) {
    // 0x80..0x9F; 0 where Windows-1252 defines nothing.
    static constexpr char16_t kHigh[32] = {0x20AC, 0,      0x201A, 0x0192, 0x201E, 0x2026, 0x2020, 0x2021,
                                           0x02C6, 0x2030, 0x0160, 0x2039, 0x0152, 0,      0x017D, 0,
                                           0,      0x2018, 0x2019, 0x201C, 0x201D, 0x2022, 0x2013, 0x2014,
                                           0x02DC, 0x2122, 0x0161, 0x203A, 0x0153, 0,      0x017E, 0x0178};
    if (byte >= 0x80 && byte <= 0x9F && kHigh[byte - 0x80] != 0) return kHigh[byte - 0x80];
    return byte;
}

std::string windows_1252_to_utf8(std::string_view s) {
    std::string out;
    out.reserve(s.size() + s.size() / 4);
    for (char c : s) append_utf8(out, windows_1252_code_point(static_cast<unsigned char>(c)));
    return out;
}

std::string to_utf8_name(std::string_view s) { return is_valid_utf8(s) ? std::string(s) : windows_1252_to_utf8(s); }

std::size_t find_non_text_byte(std::string_view line, bool windows_1252) {
    for (std::size_t i = 0; i < line.size(); ++i) {
        const auto c = static_cast<unsigned char>(line[i]);
        if ((c < 0x20 && c != '\t') || c == 0x7F) return i;
        if (windows_1252 && c >= 0x80 && c <= 0x9F && windows_1252_code_point(c) == c) return i;
    }
    return std::string_view::npos;
}

std::string_view utf8_prefix(std::string_view s, std::size_t max_bytes) {
    if (s.size() <= max_bytes) return s;
    std::size_t end = max_bytes;
    // Back off continuation bytes (10xxxxxx) to the start of their character.
    while (end > 0 && (static_cast<unsigned char>(s[end]) & 0xC0) == 0x80) --end;
    return s.substr(0, end);
}

}  // namespace detail
}  // namespace facecap_pcl
