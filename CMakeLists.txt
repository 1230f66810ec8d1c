cmake_minimum_required(VERSION 3.18)
project(asanet LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# ASANET_INPLACE=ON (scripts/dev_build.sh) builds the modules for python/asanet/ so the source
# tree runs with PYTHONPATH=python; wheels (pip install) use the install() rules below.
option(ASANET_INPLACE "Write the native modules into python/asanet/" OFF)
# ASANET_SANITIZE=ON (scripts/sanitize.sh) builds both modules with AddressSanitizer and
# UndefinedBehaviorSanitizer, float-to-int overflow included (any report aborts); a Python without
# them needs libasan preloaded.
option(ASANET_SANITIZE "Build the native modules with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
set(ASANET_SANITIZER_FLAGS -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer -g)

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)

# ---------------------------------------------------------------------------------------------
# asanet._C: torch custom ops (dispatcher-registered, no pybind11, no torch_python).
# ---------------------------------------------------------------------------------------------
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import torch; print(torch.utils.cmake_prefix_path, end='')"
  OUTPUT_VARIABLE ASANET_TORCH_PREFIX RESULT_VARIABLE _torch_rc)
if(NOT _torch_rc EQUAL 0)
  message(FATAL_ERROR "asanet: torch must be installed in the build's Python (${Python_EXECUTABLE}); "
                      "install torch==2.13.0 first and build with pip install --no-build-isolation .")
endif()
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import torch; print(torch.__version__, end='')"
  OUTPUT_VARIABLE ASANET_TORCH_VERSION)
list(APPEND CMAKE_PREFIX_PATH "${ASANET_TORCH_PREFIX}")
find_package(Torch REQUIRED)

file(GLOB ASANET_OPS_SOURCES CONFIGURE_DEPENDS
     "${CMAKE_CURRENT_SOURCE_DIR}/csrc/ops/*.cpp"
     "${CMAKE_CURRENT_SOURCE_DIR}/csrc/ops/cpu/*.cpp")
Python_add_library(_C MODULE WITH_SOABI ${ASANET_OPS_SOURCES})
# The op entry points, the autograd functions and the registration each parse the same large torch
# headers: merged into unity units of four sources, those headers are compiled twice instead of
# eight times. The per-capability kernel units added below have source-level compile options and
# definitions, which CMake never merges, so each keeps its own vector flags.
set_target_properties(_C PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 4)
target_include_directories(_C PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/csrc/ops")
target_link_libraries(_C PRIVATE ${TORCH_LIBRARIES})
# at::parallel_for is inline and, in torch's OpenMP build, parallel only where the including
# unit is compiled with OpenMP. The libgomp.so.1 it then needs is the one torch has loaded.
find_package(OpenMP REQUIRED COMPONENTS CXX)
target_link_libraries(_C PRIVATE OpenMP::OpenMP_CXX)
target_compile_definitions(_C PRIVATE ASANET_TORCH_VERSION="${ASANET_TORCH_VERSION}")
target_compile_options(_C PRIVATE -O3 -Wall -Wno-unused-parameter)

# AVX2 translation units: built for the AVX2 capability beside the generic build of the same
# source and chosen at run time (see csrc/ops/common/cpu_dispatch.h); a few also for AVX-512.
file(GLOB ASANET_OPS_AVX2_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/ops/cpu/vectorized/*.cpp")
# Kernels also built for the AVX-512 capability (chosen when ATen's own capability is AVX512).
set(ASANET_OPS_AVX512_KERNELS auto_select_kernels inverse_warp_kernels ssim_kernels)
if(ASANET_OPS_AVX2_SOURCES AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  foreach(_src ${ASANET_OPS_AVX2_SOURCES})
    get_filename_component(_name "${_src}" NAME_WE)
    set(_avx2 "${CMAKE_CURRENT_BINARY_DIR}/avx2/${_name}.AVX2.cpp")
    set(_default "${CMAKE_CURRENT_BINARY_DIR}/avx2/${_name}.DEFAULT.cpp")
    file(MAKE_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/avx2")
    file(WRITE "${_avx2}" "#include \"${_src}\"\n")
    file(WRITE "${_default}" "#include \"${_src}\"\n")
    target_sources(_C PRIVATE "${_avx2}" "${_default}")
    set_source_files_properties("${_avx2}" PROPERTIES
      COMPILE_OPTIONS "-mavx2;-mfma;-mf16c"
      COMPILE_DEFINITIONS "CPU_CAPABILITY=AVX2;CPU_CAPABILITY_AVX2")
    set_source_files_properties("${_default}" PROPERTIES
      COMPILE_DEFINITIONS "CPU_CAPABILITY=DEFAULT")
    # auto_select is bound by memory writes: with AVX-512 every vector store fills a whole
    # 64-byte cache line, which the CPU can then claim without reading it first. inverse_warp
    # handles 16 pixels a step (its taps read from pixel-major cells, no gathers). The SSIM and
    # photometric-error kernels run 16 columns a step (their row tails overlap, never scalar).
    if(_name IN_LIST ASANET_OPS_AVX512_KERNELS)
      set(_avx512 "${CMAKE_CURRENT_BINARY_DIR}/avx2/${_name}.AVX512.cpp")
      file(WRITE "${_avx512}" "#include \"${_src}\"\n")
      target_sources(_C PRIVATE "${_avx512}")
      set_source_files_properties("${_avx512}" PROPERTIES
        # (ATen's AVX-512 float-to-int conversion trips a false -Wmaybe-uninitialized in GCC 12.)
        COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vl;-mavx512dq;-mfma;-mf16c;-Wno-maybe-uninitialized;-Wno-uninitialized"
        COMPILE_DEFINITIONS "CPU_CAPABILITY=AVX512;CPU_CAPABILITY_AVX512")
    endif()
  endforeach()
  target_compile_definitions(_C PRIVATE ASANET_HAVE_AVX2_UNIT ASANET_HAVE_AVX512_UNIT)
elseif(ASANET_OPS_AVX2_SOURCES)
  foreach(_src ${ASANET_OPS_AVX2_SOURCES})
    get_filename_component(_name "${_src}" NAME_WE)
    set(_default "${CMAKE_CURRENT_BINARY_DIR}/avx2/${_name}.DEFAULT.cpp")
    file(WRITE "${_default}" "#include \"${_src}\"\n")
    target_sources(_C PRIVATE "${_default}")
    set_source_files_properties("${_default}" PROPERTIES COMPILE_DEFINITIONS "CPU_CAPABILITY=DEFAULT")
  endforeach()
endif()

# ---------------------------------------------------------------------------------------------
# asanet._geometry: Eigen behind pybind11 (numpy in and out, never links torch).
# ---------------------------------------------------------------------------------------------
file(GLOB ASANET_GEOMETRY_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/csrc/geometry/*.cpp")
if(ASANET_GEOMETRY_SOURCES)
  find_package(Eigen3 3.3 REQUIRED NO_MODULE)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import pybind11; print(pybind11.get_cmake_dir(), end='')"
    OUTPUT_VARIABLE ASANET_PYBIND11_DIR)
  find_package(pybind11 CONFIG REQUIRED HINTS "${ASANET_PYBIND11_DIR}")
  pybind11_add_module(_geometry MODULE ${ASANET_GEOMETRY_SOURCES})
  target_include_directories(_geometry PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/csrc/geometry")
  target_link_libraries(_geometry PRIVATE Eigen3::Eigen)
  target_compile_options(_geometry PRIVATE -O3 -Wall)
endif()

set(ASANET_NATIVE_TARGETS _C)
if(TARGET _geometry)
  list(APPEND ASANET_NATIVE_TARGETS _geometry)
endif()

if(ASANET_SANITIZE)
  foreach(_target ${ASANET_NATIVE_TARGETS})
    target_compile_options(${_target} PRIVATE ${ASANET_SANITIZER_FLAGS})
    target_link_options(${_target} PRIVATE -fsanitize=address,undefined,float-cast-overflow)
  endforeach()
endif()

# The torch version the ops were built against; checked at import (asanet/_native.py).
set(ASANET_BUILD_INFO "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py")
file(WRITE "${ASANET_BUILD_INFO}" "# Written by CMake at build time.\nTORCH_VERSION = \"${ASANET_TORCH_VERSION}\"\n")

if(ASANET_INPLACE)
  # scripts/dev_build.sh moves these into python/asanet/ atomically (a running test never loads
  # a half-written module).
  set_target_properties(${ASANET_NATIVE_TARGETS} PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}/inplace")
  file(COPY "${ASANET_BUILD_INFO}" DESTINATION "${CMAKE_CURRENT_BINARY_DIR}/inplace")
else()
  install(TARGETS ${ASANET_NATIVE_TARGETS} LIBRARY DESTINATION asanet)
  install(FILES "${ASANET_BUILD_INFO}" DESTINATION asanet)
endif()
