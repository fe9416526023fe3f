// SPDX-License-Identifier: MIT
// facecap_pcl: an option enum's names, in one table that parses and prints them.
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

namespace facecap_pcl {
namespace detail {

template <class Enum>
struct EnumName {
    Enum value;
    const char* name;
};

/// The names of `Table`, in its order, built once.
template <const auto& Table>
const std::vector<std::string>& enum_names_of() {
    static const std::vector<std::string> names = [] {
        std::vector<std::string> v;
        for (const auto& e : Table) v.emplace_back(e.name);
        return v;
    }();
    return names;
}

/// The value named `name`. \throws std::invalid_argument "unknown <what>
/// 'name' (expected a, b or c)", listing every name of `table`.
template <class Enum, std::size_t N>
Enum parse_enum(const EnumName<Enum> (&table)[N], const std::string& name, const char* what) {
    for (const EnumName<Enum>& e : table)
        if (name == e.name) return e.value;
    std::string expected;
    for (std::size_t k = 0; k < N; ++k)
        expected += (k == 0 ? "" : k + 1 == N ? " or " : ", ") + std::string(table[k].name);
    throw std::invalid_argument("unknown " + std::string(what) + " '" + name + "' (expected " + expected + ")");
}

/// The name of `value` in `table`.
template <class Enum, std::size_t N>
std::string enum_name(const EnumName<Enum> (&table)[N], Enum value) {
    for (const EnumName<Enum>& e : table)
        if (e.value == value) return e.name;
    throw std::logic_error("an enum value without a name");
}

}  // namespace detail
}  // namespace facecap_pcl
