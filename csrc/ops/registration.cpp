// The schemas of every asanet operator, in one place (torchvision's layout). The kernels are
// registered per backend in cpu/<op>.cpp with TORCH_LIBRARY_IMPL, autograd in autograd.cpp (as in
// torchvision); fake kernels are registered from Python (python/asanet/ops/).
//
// Backward passes are ops of their own so that torch.compile and opcheck see them too.
#include <Python.h>
#include <torch/library.h>

#include "common/kernel_builds.h"

TORCH_LIBRARY(asanet, m) {
  // docs/operators.md#inverse_warp. src: one or more parts (B,C_i,H,W) sampled together (warped: one
  // tensor per part), depth (B,1,H,W), K (3,3) or (B,3,3), src_T_tgt (B,3,4) or (B,H,W,3,4).
  m.def("inverse_warp(Tensor[] src, Tensor depth, Tensor K, Tensor src_T_tgt, str padding_mode) "
        "-> (Tensor[] warped, Tensor coords, Tensor z, Tensor valid)");
  // grad_warped: one per part, empty for zeros (as grad_coords, grad_z). output_mask: one entry per
  // part of src, then depth, then src_T_tgt; the gradients not asked for come back empty.
  m.def("_inverse_warp_backward(Tensor[] grad_warped, Tensor grad_coords, Tensor grad_z, "
        "Tensor[] src, Tensor depth, Tensor K, Tensor src_T_tgt, str padding_mode, bool[] output_mask) "
        "-> (Tensor[] grad_src, Tensor grad_depth, Tensor grad_src_T_tgt)");
  // docs/operators.md#inverse_warp_geometric. As inverse_warp, the last part of src the source
  // depth (B,1,H,W); -> the samples and the geometric error of paper eq. 5 (B,1,H,W), in one pass.
  m.def("inverse_warp_geometric(Tensor[] src, Tensor depth, Tensor K, Tensor src_T_tgt, str padding_mode) "
        "-> (Tensor[] warped, Tensor geometric_error)");
  // sampled_depth: the forward's last part of warped. grad_warped and grad_geometric_error empty
  // for zeros; output_mask as _inverse_warp_backward's.
  m.def("_inverse_warp_geometric_backward(Tensor[] grad_warped, Tensor grad_geometric_error, "
        "Tensor sampled_depth, Tensor[] src, Tensor depth, Tensor K, Tensor src_T_tgt, str padding_mode, "
        "bool[] output_mask) -> (Tensor[] grad_src, Tensor grad_depth, Tensor grad_src_T_tgt)");

  // docs/operators.md#ssim. x, y (B,C,H,W) -> SSIM map (B,C,H,W).
  m.def("ssim(Tensor x, Tensor y) -> Tensor");
  // output_mask says which gradients to compute; the others come back empty (numel 0).
  m.def("_ssim_backward(Tensor grad, Tensor x, Tensor y, bool[2] output_mask) -> (Tensor grad_x, Tensor grad_y)");

  // docs/operators.md#photometric_error. pred, target (B,C,H,W) -> photometric error (B,1,H,W).
  m.def("photometric_error(Tensor pred, Tensor target, float alpha) -> Tensor");
  m.def("_photometric_error_backward(Tensor grad, Tensor pred, Tensor target, float alpha, bool[2] output_mask) "
        "-> (Tensor grad_pred, Tensor grad_target)");

  // docs/operators.md#geometric_error, paper eq. 5.
  // z, interpolated_depth (B,1,H,W) -> |z - D'| / (z + D') (B,1,H,W).
  m.def("geometric_error(Tensor z, Tensor interpolated_depth) -> Tensor");
  m.def("_geometric_error_backward(Tensor grad, Tensor z, Tensor interpolated_depth, bool[2] output_mask) "
        "-> (Tensor grad_z, Tensor grad_interpolated_depth)");

  // docs/operators.md#motion_field_pose, paper §3.3. residual (B,6,H,W) (rotation vector, then
  // translation), src_T_tgt (B,3,4) or (B,4,4) -> per-pixel exp(residual) · src_T_tgt (B,H,W,3,4).
  m.def("motion_field_pose(Tensor residual, Tensor src_T_tgt) -> Tensor");
  m.def("_motion_field_pose_backward(Tensor grad, Tensor residual, Tensor src_T_tgt, bool[2] output_mask) "
        "-> (Tensor grad_residual, Tensor grad_src_T_tgt)");

  // docs/operators.md#auto_select. All error inputs (B,S,H,W). Without ge inputs, ge and ge_index
  // come back empty (numel 0), and so does dynamic_mask without pe_dynamic (it would be all zeros).
  // route (B,1,H,W) int32 encodes what the backward needs per pixel (selected sources, auto-mask,
  // rigid or dynamic entries); the Python wrapper does not return it.
  m.def("auto_select(Tensor pe_rigid, Tensor? pe_identity, Tensor? pe_dynamic, Tensor? ge_rigid, "
        "Tensor? ge_dynamic, float eta) "
        "-> (Tensor pe, Tensor ge, Tensor auto_mask, Tensor dynamic_mask, Tensor pe_index, Tensor ge_index, "
        "Tensor route)");
  // Routes grad_pe / grad_ge (B,1,H,W) into the selected entry of the (B,S,H,W) inputs; grad_ge
  // empty without ge inputs.
  m.def("_auto_select_backward(Tensor grad_pe, Tensor grad_ge, Tensor route, int sources, "
        "bool[4] output_mask) "
        "-> (Tensor grad_pe_rigid, Tensor grad_pe_dynamic, Tensor grad_ge_rigid, Tensor grad_ge_dynamic)");
}

#ifndef ASANET_TORCH_VERSION
#define ASANET_TORCH_VERSION "unknown"
#endif

// A minimal Python module: importing asanet._C runs the static registrations above. No
// pybind11 here (it would clash with torch's copy); the module carries the build's torch version,
// so that asanet/_native.py can refuse a mismatched torch with a clear message, and
// kernel_builds().

//! kernel_builds() -> {table name: "DEFAULT" | "AVX2" | "AVX512"}: the build of each kernel
//! table that runs on this CPU (common/kernel_builds.h).
static PyObject* kernel_builds(PyObject* /*module*/, PyObject* /*unused*/) {
  PyObject* builds = PyDict_New();
  if (builds == nullptr) return nullptr;
  for (const auto& [name, chosen] : asanet::cpu::kernel_tables()) {
    PyObject* build = PyUnicode_FromString(chosen());
    if (build == nullptr || PyDict_SetItemString(builds, name, build) != 0) {
      Py_XDECREF(build);
      Py_DECREF(builds);
      return nullptr;
    }
    Py_DECREF(build);
  }
  return builds;
}

static PyMethodDef asanet_C_methods[] = {
    {"kernel_builds", kernel_builds, METH_NOARGS,
     "The build (DEFAULT, AVX2 or AVX512) of each kernel table that runs on this CPU, by table name."},
    {nullptr, nullptr, 0, nullptr}};

static PyModuleDef asanet_C_module = {PyModuleDef_HEAD_INIT, "_C", "asanet torch custom ops", -1,
                                      asanet_C_methods};

extern "C" PyMODINIT_FUNC PyInit__C(void) {
  PyObject* module = PyModule_Create(&asanet_C_module);
  if (module != nullptr) {
    PyModule_AddStringConstant(module, "TORCH_VERSION", ASANET_TORCH_VERSION);
  }
  return module;
}
