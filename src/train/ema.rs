//! An exponential moving average of a network's variables (weights and batch-norm running
//! statistics), updated after every SGD step and used for validation and checkpoints.
//!
//! Why: at batch 16 the batch-norm running statistics follow the last few batches, and late
//! in training the held-out error of consecutive epochs swung by 5 % with the learning rate
//! near zero. The average over a few hundred steps is a steadier network than any one step.

use tch::{nn, Tensor};

pub struct Ema {
    /// (variable, shadow) for every variable of the var store.
    vars: Vec<(Tensor, Tensor)>,
    decay: f64,
}

impl Ema {
    /// Shadows start as copies of the variables.
    pub fn new(vs: &nn::VarStore, decay: f64) -> Self {
        let _no_grad = tch::no_grad_guard();
        let vars = vs.variables().into_values().map(|t| {
            let shadow = t.detach().copy();
            (t, shadow)
        });
        Self { vars: vars.collect(), decay }
    }

    /// The decay after `step` steps (counting from 0): `decay`, warmed up as
    /// (1 + step) / (10 + step) so the average soon forgets the random initialisation.
    pub fn decay_at(&self, step: u64) -> f64 {
        self.decay.min((1.0 + step as f64) / (10.0 + step as f64))
    }

    /// shadow = d * shadow + (1 - d) * variable.
    pub fn update(&mut self, step: u64) {
        let d = self.decay_at(step);
        let _no_grad = tch::no_grad_guard();
        for (v, s) in &mut self.vars {
            let _ = s.g_mul_scalar_(d).g_add_(&(v.detach() * (1.0 - d)));
        }
    }

    /// Exchanges the variables and their shadows (exactly: copies, no arithmetic). Called
    /// twice, everything is as before.
    pub fn swap(&mut self) {
        let _no_grad = tch::no_grad_guard();
        for (v, s) in &mut self.vars {
            let held = v.detach().copy();
            v.copy_(s);
            s.copy_(&held);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn average_and_swap() {
        let vs = nn::VarStore::new(Device::Cpu);
        let w = vs.root().var("w", &[3], nn::Init::Const(1.0));
        let mut ema = Ema::new(&vs, 0.5);
        assert_eq!(ema.decay_at(0), 0.1);
        assert_eq!(ema.decay_at(1000), 0.5);
        tch::no_grad(|| w.detach().copy_(&Tensor::from_slice(&[3.0f32, 5.0, 7.0])));
        ema.update(1000); // shadow = 0.5 * 1 + 0.5 * w
        ema.swap();
        assert_eq!(Vec::<f32>::try_from(&w.detach()).unwrap(), vec![2.0, 3.0, 4.0]);
        ema.swap();
        assert_eq!(Vec::<f32>::try_from(&w.detach()).unwrap(), vec![3.0, 5.0, 7.0]);
        assert_eq!(w.kind(), Kind::Float);
    }
}
