//! Parameter bookkeeping the training loop needs and burn 0.22 does not offer directly.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// FNV-1a of a module path: a stable id per parameter.
fn path_id(path: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in path.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

struct StableIds {
    path: Vec<String>,
}

impl ModuleMapper for StableIds {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (_, value, mapper) = param.consume();
        Param::from_mapped_value(ParamId::from(path_id(&self.path.join("."))), value, mapper)
    }
}

/// Gives every float parameter an id derived from its module path, so a freshly built model
/// matches the optimizer state (keyed by `ParamId`) saved from another process.
pub fn stable_param_ids<M: Module>(model: M) -> M {
    model.map(&mut StableIds { path: Vec::new() })
}

struct Ids(Vec<ParamId>, Vec<String>, Vec<String>);

impl ModuleVisitor for Ids {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.1.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.1.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.id);
        self.2.push(self.1.join("."));
    }
}

/// (id, module path) of every float parameter, in module order.
pub fn param_ids<M: Module>(model: &M) -> Vec<(ParamId, String)> {
    let mut v = Ids(Vec::new(), Vec::new(), Vec::new());
    model.visit(&mut v);
    v.0.into_iter().zip(v.2).collect()
}

struct SqNorm<'a> {
    grads: &'a GradientsParams,
    total: f64,
}

impl ModuleVisitor for SqNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s: f32 = g.square().sum().into_scalar();
            self.total += s as f64;
        }
    }
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    coef: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register::<D>(param.id, g.mul_scalar(self.coef));
        }
    }
}

/// `torch.nn.utils.clip_grad_norm_(params, max_norm)`: the global L2 norm over all gradients;
/// if above `max_norm` every gradient is scaled by `max_norm / (norm + 1e-6)`. Returns the norm
/// before clipping (NaN/inf when a gradient is not finite).
pub fn clip_grad_norm<M: Module>(model: &M, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let mut n = SqNorm { grads, total: 0.0 };
    model.visit(&mut n);
    let norm = n.total.sqrt();
    let coef = max_norm / (norm + 1e-6);
    if norm.is_finite() && coef < 1.0 {
        model.visit(&mut Scale {
            grads,
            coef: coef as f32,
        });
    }
    norm
}
