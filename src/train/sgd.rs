//! SGD with momentum and weight decay, as torch.optim.SGD (dampening 0, not Nesterov), with
//! its momentum buffers saved and loaded so that a resumed run continues exactly.

use std::path::Path;

use tch::{nn, Tensor};

use super::checkpoint::CheckpointError;

pub struct Sgd {
    /// (name, parameter, momentum buffer), sorted by name.
    params: Vec<(String, Tensor, Tensor)>,
    momentum: f64,
    weight_decay: f64,
}

impl Sgd {
    pub fn new(vs: &nn::VarStore, momentum: f64, weight_decay: f64) -> Self {
        let vars = vs.variables();
        let mut params: Vec<(String, Tensor, Tensor)> = vars
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .map(|(n, t)| {
                let buf = t.zeros_like();
                (n, t, buf)
            })
            .collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        Self { params, momentum, weight_decay }
    }

    pub fn zero_grad(&mut self) {
        for (_, p, _) in &mut self.params {
            p.zero_grad();
        }
    }

    /// d = grad + weight_decay * p; buf = momentum * buf + d; p -= lr * buf.
    pub fn step(&mut self, lr: f64) {
        let _no_grad = tch::no_grad_guard();
        for (_, p, buf) in &mut self.params {
            let g = p.grad();
            if !g.defined() {
                continue;
            }
            let d = g + &*p * self.weight_decay;
            let _ = buf.g_mul_scalar_(self.momentum).g_add_(&d);
            let _ = p.g_sub_(&(&*buf * lr));
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), tch::TchError> {
        let named: Vec<(&str, &Tensor)> = self.params.iter().map(|(n, _, b)| (n.as_str(), b)).collect();
        Tensor::write_safetensors(&named, path)
    }

    pub fn load(&mut self, path: &Path) -> Result<(), CheckpointError> {
        let architecture = |reason: String| CheckpointError::Architecture { path: path.to_path_buf(), reason };
        let loaded = Tensor::read_safetensors(path).map_err(|e| CheckpointError::Unreadable {
            what: "optimizer state",
            path: path.to_path_buf(),
            reason: crate::util::one_line(&e.to_string()),
        })?;
        let loaded: std::collections::HashMap<String, Tensor> = loaded.into_iter().collect();
        for (n, _, buf) in &mut self.params {
            let t = loaded.get(n).ok_or_else(|| architecture(format!("optimizer state has no '{n}'")))?;
            if t.size() != buf.size() {
                return Err(architecture(format!("optimizer state '{n}' has shape {:?}, the model {:?}", t.size(), buf.size())));
            }
            let _no_grad = tch::no_grad_guard();
            buf.copy_(t);
        }
        Ok(())
    }
}
