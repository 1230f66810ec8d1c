// Autograd of every asanet operator (docs/operators.md), registered for the Autograd key in C++.
//
// Each op's autograd kernel records one node (torch::autograd::Function) and runs the op below
// autograd; the node's backward calls the op's backward op through the dispatcher (so fake
// kernels, torch.compile and opcheck see it), asking by its output_mask only for the gradients
// autograd needs, and returns no gradient for the others. Outputs that carry no gradient (masks,
// indices, routes, valid) are marked non-differentiable; where an op has several differentiable
// outputs, an output the loss does not use arrives as an undefined gradient, which the backward
// ops read as zeros (an empty tensor), instead of a zero-filled one.
//
// Registered in C++ rather than with torch.library.register_autograd: a forward and its
// backward then cross into Python for neither (the cost per op of the Python route:
// docs/performance.md, operator overhead).
#include <ATen/core/dispatch/Dispatcher.h>
#include <torch/csrc/autograd/custom_function.h>
#include <torch/library.h>

#include <array>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

namespace asanet {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

//! The dispatcher's handle of op `name` ("asanet::..."); each call site keeps it in a static,
//! looked up on first use (after every registration has run).
template <typename Signature>
c10::TypedOperatorHandle<Signature> find_op(const char* name) {
  return c10::Dispatcher::singleton().findSchemaOrThrow(name, "").typed<Signature>();
}

//! An output gradient autograd did not materialise, as the backward ops take it: empty (zeros).
at::Tensor or_empty(const at::Tensor& grad, const at::Tensor& like) {
  return grad.defined() ? grad : like.new_empty({0});
}

//! A computed gradient where it was asked for, else none.
at::Tensor if_needed(bool needed, const at::Tensor& gradient) { return needed ? gradient : at::Tensor(); }

// ---------------------------------------------------------------------------------------------
// The ops of two differentiable inputs and constants: ssim, photometric_error (alpha),
// geometric_error, motion_field_pose. Their backward ops take
// (grad, first, second, constants..., output_mask) and return the two input gradients.
// ---------------------------------------------------------------------------------------------

template <typename Names, typename... Constants>
struct PairFunction : torch::autograd::Function<PairFunction<Names, Constants...>> {
  using ForwardSignature = at::Tensor(const at::Tensor&, const at::Tensor&, Constants...);
  using BackwardSignature = std::tuple<at::Tensor, at::Tensor>(const at::Tensor&, const at::Tensor&,
                                                               const at::Tensor&, Constants..., std::array<bool, 2>);

  static variable_list forward(AutogradContext* ctx, const at::Tensor& first, const at::Tensor& second,
                               Constants... constants) {
    ctx->save_for_backward({first, second});
    ctx->saved_data["constants"] = c10::ivalue::Tuple::create({c10::IValue(constants)...});
    static const auto op = find_op<ForwardSignature>(Names::forward);
    at::AutoDispatchBelowADInplaceOrView below_autograd;
    return {op.call(first, second, constants...)};
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    return backward_with(ctx, grads, std::index_sequence_for<Constants...>{});
  }

 private:
  template <size_t... I>
  static variable_list backward_with(AutogradContext* ctx, const variable_list& grads, std::index_sequence<I...>) {
    const variable_list saved = ctx->get_saved_variables();
    const auto constants = ctx->saved_data["constants"].toTuple();
    const std::array<bool, 2> output_mask = {ctx->needs_input_grad(0), ctx->needs_input_grad(1)};
    static const auto op = find_op<BackwardSignature>(Names::backward);
    auto [grad_first, grad_second] =
        op.call(grads[0], saved[0], saved[1], constants->elements()[I].template to<Constants>()..., output_mask);
    // One entry per forward argument: the constants get none.
    return {if_needed(output_mask[0], grad_first), if_needed(output_mask[1], grad_second),
            (static_cast<void>(I), at::Tensor())...};
  }
};

template <typename Names, typename... Constants>
at::Tensor pair_autograd(const at::Tensor& first, const at::Tensor& second, Constants... constants) {
  return PairFunction<Names, Constants...>::apply(first, second, constants...)[0];
}

struct SsimNames {
  static constexpr const char* forward = "asanet::ssim";
  static constexpr const char* backward = "asanet::_ssim_backward";
};
struct PhotometricErrorNames {
  static constexpr const char* forward = "asanet::photometric_error";
  static constexpr const char* backward = "asanet::_photometric_error_backward";
};
struct GeometricErrorNames {
  static constexpr const char* forward = "asanet::geometric_error";
  static constexpr const char* backward = "asanet::_geometric_error_backward";
};
struct MotionFieldPoseNames {
  static constexpr const char* forward = "asanet::motion_field_pose";
  static constexpr const char* backward = "asanet::_motion_field_pose_backward";
};

// ---------------------------------------------------------------------------------------------
// inverse_warp(src[], depth, K, src_T_tgt, padding_mode) -> (warped[], coords, z, valid).
// Gradients to each part of src, depth and src_T_tgt; K is a constant (no gradient); valid is
// non-differentiable.
// ---------------------------------------------------------------------------------------------

using WarpOutputs = std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor, at::Tensor>;
using WarpSignature = WarpOutputs(at::TensorList, const at::Tensor&, const at::Tensor&, const at::Tensor&,
                                  c10::string_view);
using WarpBackwardSignature = std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor>(
    at::TensorList, const at::Tensor&, const at::Tensor&, at::TensorList, const at::Tensor&, const at::Tensor&,
    const at::Tensor&, c10::string_view, const c10::List<bool>&);

//! What both warps save for the backward: the parts of src, depth, K, src_T_tgt (then, for
//! inverse_warp_geometric, the sampled depth), the number of parts and the padding mode.
void save_warp_inputs(AutogradContext* ctx, at::TensorList src, const at::Tensor& depth, const at::Tensor& K,
                      const at::Tensor& src_T_tgt, c10::string_view padding_mode, variable_list more = {}) {
  variable_list saved(src.begin(), src.end());
  saved.insert(saved.end(), {depth, K, src_T_tgt});
  saved.insert(saved.end(), more.begin(), more.end());
  ctx->save_for_backward(saved);
  ctx->saved_data["parts"] = static_cast<int64_t>(src.size());
  ctx->saved_data["padding_mode"] = std::string(padding_mode);
  ctx->set_materialize_grads(false);
}

//! The saved inputs of a warp and the gradients autograd asks of its backward op.
struct SavedWarp {
  explicit SavedWarp(AutogradContext* ctx)
      : saved(ctx->get_saved_variables()), parts(ctx->saved_data["parts"].toInt()),
        padding_mode(ctx->saved_data["padding_mode"].toStringRef()) {
    // Autograd's inputs: the parts, depth, K, src_T_tgt.
    for (int64_t part = 0; part < parts; ++part) output_mask.push_back(ctx->needs_input_grad(part));
    needs_depth = ctx->needs_input_grad(parts);
    needs_pose = ctx->needs_input_grad(parts + 2);
    output_mask.push_back(needs_depth);
    output_mask.push_back(needs_pose);
  }
  at::TensorList src() const { return at::TensorList(saved.data(), parts); }
  const at::Tensor& depth() const { return saved[parts]; }
  const at::Tensor& K() const { return saved[parts + 1]; }
  const at::Tensor& src_T_tgt() const { return saved[parts + 2]; }
  //! grads' first `parts` entries (one per part of warped), empty where undefined.
  variable_list grad_warped(const variable_list& grads) const {
    variable_list result;
    for (int64_t part = 0; part < parts; ++part) result.push_back(or_empty(grads[part], depth()));
    return result;
  }
  //! One entry per forward argument: the parts of src, depth, K, src_T_tgt, padding_mode.
  variable_list input_gradients(const std::vector<at::Tensor>& grad_src, const at::Tensor& grad_depth,
                                const at::Tensor& grad_pose) const {
    variable_list result;
    for (int64_t part = 0; part < parts; ++part) result.push_back(if_needed(output_mask.get(part), grad_src[part]));
    result.insert(result.end(), {if_needed(needs_depth, grad_depth), at::Tensor(), if_needed(needs_pose, grad_pose),
                                 at::Tensor()});
    return result;
  }

  variable_list saved;
  int64_t parts;
  std::string padding_mode;
  c10::List<bool> output_mask;
  bool needs_depth, needs_pose;
};

struct InverseWarpFunction : torch::autograd::Function<InverseWarpFunction> {
  static variable_list forward(AutogradContext* ctx, at::TensorList src, const at::Tensor& depth,
                               const at::Tensor& K, const at::Tensor& src_T_tgt, c10::string_view padding_mode) {
    save_warp_inputs(ctx, src, depth, K, src_T_tgt, padding_mode);
    static const auto op = find_op<WarpSignature>("asanet::inverse_warp");
    at::AutoDispatchBelowADInplaceOrView below_autograd;
    auto [warped, coords, z, valid] = op.call(src, depth, K, src_T_tgt, padding_mode);
    ctx->mark_non_differentiable({valid});
    variable_list outputs = std::move(warped);
    outputs.insert(outputs.end(), {coords, z, valid});
    return outputs;
  }

  // grads: one per part of warped, then coords, z, valid.
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const SavedWarp w(ctx);
    static const auto op = find_op<WarpBackwardSignature>("asanet::_inverse_warp_backward");
    auto [grad_src, grad_depth, grad_pose] =
        op.call(w.grad_warped(grads), or_empty(grads[w.parts], w.depth()), or_empty(grads[w.parts + 1], w.depth()),
                w.src(), w.depth(), w.K(), w.src_T_tgt(), w.padding_mode, w.output_mask);
    return w.input_gradients(grad_src, grad_depth, grad_pose);
  }
};

WarpOutputs inverse_warp_autograd(at::TensorList src, const at::Tensor& depth, const at::Tensor& K,
                                  const at::Tensor& src_T_tgt, c10::string_view padding_mode) {
  variable_list outputs = InverseWarpFunction::apply(src, depth, K, src_T_tgt, padding_mode);
  const size_t parts = src.size();
  std::vector<at::Tensor> warped(outputs.begin(), outputs.begin() + parts);
  return {std::move(warped), outputs[parts], outputs[parts + 1], outputs[parts + 2]};
}

// ---------------------------------------------------------------------------------------------
// inverse_warp_geometric(src[], depth, K, src_T_tgt, padding_mode) -> (warped[], geometric_error).
// As inverse_warp; the backward also takes the sampled depth (the last part of warped).
// ---------------------------------------------------------------------------------------------

using GeometricWarpOutputs = std::tuple<std::vector<at::Tensor>, at::Tensor>;
using GeometricWarpSignature = GeometricWarpOutputs(at::TensorList, const at::Tensor&, const at::Tensor&,
                                                    const at::Tensor&, c10::string_view);
using GeometricWarpBackwardSignature = std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor>(
    at::TensorList, const at::Tensor&, const at::Tensor&, at::TensorList, const at::Tensor&, const at::Tensor&,
    const at::Tensor&, c10::string_view, const c10::List<bool>&);

struct InverseWarpGeometricFunction : torch::autograd::Function<InverseWarpGeometricFunction> {
  static variable_list forward(AutogradContext* ctx, at::TensorList src, const at::Tensor& depth,
                               const at::Tensor& K, const at::Tensor& src_T_tgt, c10::string_view padding_mode) {
    static const auto op = find_op<GeometricWarpSignature>("asanet::inverse_warp_geometric");
    at::AutoDispatchBelowADInplaceOrView below_autograd;
    auto [warped, geometric_error] = op.call(src, depth, K, src_T_tgt, padding_mode);
    save_warp_inputs(ctx, src, depth, K, src_T_tgt, padding_mode, {warped.back()});
    variable_list outputs = std::move(warped);
    outputs.push_back(geometric_error);
    return outputs;
  }

  // grads: one per part of warped, then geometric_error.
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const SavedWarp w(ctx);
    static const auto op = find_op<GeometricWarpBackwardSignature>("asanet::_inverse_warp_geometric_backward");
    auto [grad_src, grad_depth, grad_pose] =
        op.call(w.grad_warped(grads), or_empty(grads[w.parts], w.depth()), w.saved[w.parts + 3], w.src(), w.depth(),
                w.K(), w.src_T_tgt(), w.padding_mode, w.output_mask);
    return w.input_gradients(grad_src, grad_depth, grad_pose);
  }
};

GeometricWarpOutputs inverse_warp_geometric_autograd(at::TensorList src, const at::Tensor& depth, const at::Tensor& K,
                                                     const at::Tensor& src_T_tgt, c10::string_view padding_mode) {
  variable_list outputs = InverseWarpGeometricFunction::apply(src, depth, K, src_T_tgt, padding_mode);
  std::vector<at::Tensor> warped(outputs.begin(), outputs.end() - 1);
  return {std::move(warped), outputs.back()};
}

// ---------------------------------------------------------------------------------------------
// auto_select(pe_rigid, pe_identity?, pe_dynamic?, ge_rigid?, ge_dynamic?, eta)
//   -> (pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, route).
// Gradients flow from pe and ge to the selected entries of pe_rigid, pe_dynamic, ge_rigid and
// ge_dynamic (the route says which); pe_identity is data (no gradient).
// ---------------------------------------------------------------------------------------------

using SelectOutputs = std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor>;
using SelectSignature = SelectOutputs(const at::Tensor&, const std::optional<at::Tensor>&,
                                      const std::optional<at::Tensor>&, const std::optional<at::Tensor>&,
                                      const std::optional<at::Tensor>&, double);
using SelectBackwardSignature = std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor>(
    const at::Tensor&, const at::Tensor&, const at::Tensor&, int64_t, std::array<bool, 4>);

bool given(const std::optional<at::Tensor>& tensor) { return tensor.has_value() && tensor->defined(); }

struct AutoSelectFunction : torch::autograd::Function<AutoSelectFunction> {
  static variable_list forward(AutogradContext* ctx, const at::Tensor& pe_rigid,
                               const std::optional<at::Tensor>& pe_identity, const std::optional<at::Tensor>& pe_dynamic,
                               const std::optional<at::Tensor>& ge_rigid, const std::optional<at::Tensor>& ge_dynamic,
                               double eta) {
    // Autograd's inputs are the given tensors only: the index of each of the five, or -1.
    const std::array<bool, 5> inputs = {true, given(pe_identity), given(pe_dynamic), given(ge_rigid), given(ge_dynamic)};
    c10::List<int64_t> edges;
    int64_t next_edge = 0;
    for (const bool present : inputs) edges.push_back(present ? next_edge++ : -1);
    ctx->saved_data["edges"] = edges;
    ctx->saved_data["has_ge"] = inputs[3];
    ctx->saved_data["sources"] = pe_rigid.size(1);
    ctx->set_materialize_grads(false);
    static const auto op = find_op<SelectSignature>("asanet::auto_select");
    at::AutoDispatchBelowADInplaceOrView below_autograd;
    auto [pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, route] =
        op.call(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta);
    // What the backward needs per pixel (sources, auto-mask, rigid or dynamic) is in the route.
    ctx->save_for_backward({route});
    ctx->saved_data["dtype"] = pe.scalar_type();
    ctx->mark_non_differentiable({auto_mask, dynamic_mask, pe_index, ge_index, route});
    return {pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, route};
  }

  // grads: pe, ge (then the non-differentiable outputs). Returns one entry per forward argument.
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const at::Tensor route = ctx->get_saved_variables()[0];
    const c10::List<int64_t> edges = ctx->saved_data["edges"].toIntList();
    const auto needs = [&](size_t input) { return edges.get(input) >= 0 && ctx->needs_input_grad(edges.get(input)); };
    // Gradients to pe_rigid, pe_dynamic, ge_rigid, ge_dynamic.
    const std::array<bool, 4> output_mask = {needs(0), needs(2), needs(3), needs(4)};
    at::Tensor grad_pe = grads[0];
    if (!grad_pe.defined()) {  // a zero per image (the kernel reads an expanded gradient without copying it)
      grad_pe = at::zeros({}, route.options().dtype(ctx->saved_data["dtype"].toScalarType())).expand_as(route);
    }
    const at::Tensor grad_ge = ctx->saved_data["has_ge"].toBool() ? or_empty(grads[1], grad_pe) : grad_pe.new_empty({0});
    static const auto op = find_op<SelectBackwardSignature>("asanet::_auto_select_backward");
    auto [grad_pe_rigid, grad_pe_dynamic, grad_ge_rigid, grad_ge_dynamic] =
        op.call(grad_pe, grad_ge, route, ctx->saved_data["sources"].toInt(), output_mask);
    return {if_needed(output_mask[0], grad_pe_rigid), at::Tensor(),
            if_needed(output_mask[1], grad_pe_dynamic), if_needed(output_mask[2], grad_ge_rigid),
            if_needed(output_mask[3], grad_ge_dynamic), at::Tensor()};
  }
};

SelectOutputs auto_select_autograd(const at::Tensor& pe_rigid, const std::optional<at::Tensor>& pe_identity,
                                   const std::optional<at::Tensor>& pe_dynamic, const std::optional<at::Tensor>& ge_rigid,
                                   const std::optional<at::Tensor>& ge_dynamic, double eta) {
  variable_list outputs = AutoSelectFunction::apply(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta);
  return {outputs[0], outputs[1], outputs[2], outputs[3], outputs[4], outputs[5], outputs[6]};
}

}  // namespace
}  // namespace asanet

TORCH_LIBRARY_IMPL(asanet, Autograd, m) {
  using namespace asanet;
  m.impl("inverse_warp", &inverse_warp_autograd);
  m.impl("inverse_warp_geometric", &inverse_warp_geometric_autograd);
  m.impl("ssim", &pair_autograd<SsimNames>);
  m.impl("photometric_error", &pair_autograd<PhotometricErrorNames, double>);
  m.impl("geometric_error", &pair_autograd<GeometricErrorNames>);
  m.impl("motion_field_pose", &pair_autograd<MotionFieldPoseNames>);
  m.impl("auto_select", &auto_select_autograd);
}
