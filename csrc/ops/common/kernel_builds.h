// The build (DEFAULT, AVX2 or AVX512) of each kernel table that runs on this CPU, by the table's
// name: each op file registers its table with KernelTableRegistration at load time, and
// asanet._C.kernel_builds() (registration.cpp) asks every registered table for its choice, made
// by the same function that picks the table (cpu_dispatch.h, chosen_build), so the answer is the
// table the op runs. Plain C++: included by files built with and without vector flags alike.
#pragma once

#include <utility>
#include <vector>

namespace asanet::cpu {

//! Returns the build name of a table's copy for this CPU ("DEFAULT", "AVX2" or "AVX512").
using ChosenBuild = const char* (*)();

//! Every registered table: (name, its ChosenBuild), in registration order. One list for the
//! whole module (an inline function's static is shared by every unit that includes it).
inline std::vector<std::pair<const char*, ChosenBuild>>& kernel_tables() {
  static std::vector<std::pair<const char*, ChosenBuild>> tables;
  return tables;
}

//! Registers a kernel table under `name`; a namespace-scope constant of an op file.
struct KernelTableRegistration {
  KernelTableRegistration(const char* name, ChosenBuild chosen) { kernel_tables().emplace_back(name, chosen); }
};

}  // namespace asanet::cpu
