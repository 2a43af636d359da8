//! Parameter values and gradients by module path (`pixel.resnet.conv1.weight`), as flat `f32`
//! vectors: for comparing two networks or two gradient computations (backends, devices,
//! shardings) and for naming a bad weight.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Bool, Int, Tensor};

/// Draws every parameter of `module` that is still lazy (Burn initialises a parameter at its
/// first use), on the device and from the generator state it has now.
pub fn materialize<M: Module>(module: &M) {
    struct V;
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let _ = p.val();
        }
        fn visit_int<const D: usize>(&mut self, p: &Param<Tensor<D, Int>>) {
            let _ = p.val();
        }
        fn visit_bool<const D: usize>(&mut self, p: &Param<Tensor<D, Bool>>) {
            let _ = p.val();
        }
    }
    module.visit(&mut V);
}

/// Every float parameter of `module`, by path, in visiting order.
pub fn named_values<M: Module>(module: &M) -> Vec<(String, Vec<f32>)> {
    collect(module, None)
}

/// The gradient in `grads` of every float parameter of `module` that has one, by path.
pub fn named_gradients<M: Module>(module: &M, grads: &GradientsParams) -> Vec<(String, Vec<f32>)> {
    collect(module, Some(grads))
}

fn collect<M: Module>(module: &M, grads: Option<&GradientsParams>) -> Vec<(String, Vec<f32>)> {
    struct V<'a> {
        grads: Option<&'a GradientsParams>,
        path: Vec<String>,
        out: Vec<(String, Vec<f32>)>,
    }
    impl ModuleVisitor for V<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.push(name.into());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let t = match self.grads {
                Some(g) => match g.get::<D>(p.id) {
                    Some(t) => t,
                    None => return,
                },
                None => p.val(),
            };
            let v = t
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 data after convert");
            self.out.push((self.path.join("."), v));
        }
    }
    let mut v = V {
        grads,
        path: Vec::new(),
        out: Vec::new(),
    };
    module.visit(&mut v);
    v.out
}
