// asanet::auto_select and asanet::_auto_select_backward on the CPU (docs/operators.md#auto_select):
// input checks (common/checks.h), output allocation, and the choice of the generic, AVX2 or
// AVX-512 build of the kernels (cpu/vectorized/auto_select_kernels.cpp, where the method is
// described).
#include <ATen/ATen.h>
#include <torch/library.h>

#include <array>
#include <vector>

#include "common/checks.h"
#include "cpu/kernel_tables.h"

namespace asanet::cpu {
namespace {

const at::Tensor* optional_ptr(const c10::optional<at::Tensor>& tensor) {
  return tensor.has_value() && tensor->defined() ? &*tensor : nullptr;
}

at::Tensor contiguous_or_undefined(const c10::optional<at::Tensor>& tensor) {
  const at::Tensor* ptr = optional_ptr(tensor);
  return ptr ? ptr->contiguous() : at::Tensor();
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor> auto_select_cpu(
    const at::Tensor& pe_rigid_in, const c10::optional<at::Tensor>& pe_identity_in,
    const c10::optional<at::Tensor>& pe_dynamic_in, const c10::optional<at::Tensor>& ge_rigid_in,
    const c10::optional<at::Tensor>& ge_dynamic_in, double eta) {
  check_auto_select_inputs("asanet.auto_select", pe_rigid_in, optional_ptr(pe_identity_in),
                                optional_ptr(pe_dynamic_in), optional_ptr(ge_rigid_in), optional_ptr(ge_dynamic_in),
                                eta);
  const at::Tensor pe_rigid = pe_rigid_in.contiguous();
  const at::Tensor pe_identity = contiguous_or_undefined(pe_identity_in);
  const at::Tensor pe_dynamic = contiguous_or_undefined(pe_dynamic_in);
  const at::Tensor ge_rigid = contiguous_or_undefined(ge_rigid_in);
  const at::Tensor ge_dynamic = contiguous_or_undefined(ge_dynamic_in);
  const int64_t batch = pe_rigid.size(0);
  const bool has_ge = ge_rigid.defined(), has_dynamic = pe_dynamic.defined();
  const auto options = pe_rigid.options();
  const std::vector<int64_t> single_shape = {batch, 1, pe_rigid.size(2), pe_rigid.size(3)};

  at::Tensor pe = at::empty(single_shape, options);
  at::Tensor auto_mask = at::empty(single_shape, options);
  // Without pe_dynamic the mask is all zeros: nothing is written, the wrapper returns a
  // broadcast zero.
  at::Tensor dynamic_mask = has_dynamic ? at::empty(pe_rigid.sizes(), options) : at::empty({0}, options);
  at::Tensor pe_index = at::empty(single_shape, options.dtype(at::kLong));
  at::Tensor ge = has_ge ? at::empty(single_shape, options) : at::empty({0}, options);
  at::Tensor ge_index = at::empty(has_ge ? single_shape : std::vector<int64_t>{0}, options.dtype(at::kLong));
  at::Tensor route = at::empty(single_shape, options.dtype(at::kInt));

  auto_select_kernels_for_this_cpu().forward(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta, pe,
                                             ge, auto_mask, dynamic_mask, pe_index, ge_index, route);
  return {pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, route};
}

// grad_pe/grad_ge (B,1,H,W) go to the selected (rigid or dynamic) entry of the argmin source,
// scaled by the auto-mask (both read from the route the forward saved); every other entry gets
// exactly 0.
//
// A gradient that is constant over each image (strides 0 over H and W: the expanded gradient of
// a mean or a sum, the usual case) is passed to the kernel as its B values instead of being
// copied out to (B,1,H,W) first.
at::Tensor contiguous_gradient(const at::Tensor& grad) {
  if (grad.numel() > 0 && grad.stride(2) == 0 && grad.stride(3) == 0) {
    return grad.as_strided({grad.size(0)}, {grad.stride(0)}).contiguous();
  }
  return grad.contiguous();
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> auto_select_backward_cpu(
    const at::Tensor& grad_pe_in, const at::Tensor& grad_ge_in, const at::Tensor& route_in, int64_t sources,
    std::array<bool, 4> output_mask) {
  check_auto_select_gradients("asanet._auto_select_backward", grad_pe_in, grad_ge_in, route_in, sources);
  const bool has_ge = grad_ge_in.numel() > 0;
  const at::Tensor grad_pe = contiguous_gradient(grad_pe_in), route = route_in.contiguous();
  const at::Tensor grad_ge = has_ge ? contiguous_gradient(grad_ge_in) : at::Tensor();

  // Without ge inputs there is no ge gradient to route: asked-for ge gradients are zeros.
  const std::vector<int64_t> shape = {route.size(0), sources, route.size(2), route.size(3)};
  const auto options = grad_pe.options();
  std::array<at::Tensor, 4> grads, computed_grads;
  for (int i = 0; i < 4; ++i) {
    const bool computed = output_mask[i] && (i < 2 || has_ge);
    grads[i] = computed ? at::empty(shape, options) : output_mask[i] ? at::zeros(shape, options) : at::empty({0}, options);
    computed_grads[i] = computed ? grads[i] : at::Tensor();
  }
  auto_select_kernels_for_this_cpu().backward(grad_pe, grad_ge, route, sources, computed_grads);
  return {grads[0], grads[1], grads[2], grads[3]};
}

}  // namespace
}  // namespace asanet::cpu

TORCH_LIBRARY_IMPL(asanet, CPU, m) {
  m.impl("auto_select", &asanet::cpu::auto_select_cpu);
  m.impl("_auto_select_backward", &asanet::cpu::auto_select_backward_cpu);
}
