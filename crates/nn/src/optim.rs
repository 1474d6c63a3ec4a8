//! AdamW with global-norm gradient clipping, learning-rate schedules, and a check that every
//! parameter receives a gradient.

use std::collections::HashMap;

use candle_core::{Result, Tensor, Var, backprop::GradStore};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

/// AdamW hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamWConfig {
    /// Base learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Clip the global gradient norm to this (None: no clipping).
    pub clip_norm: Option<f64>,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        AdamWConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-4,
            clip_norm: Some(10.0),
        }
    }
}

/// Learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LrSchedule {
    /// The base rate throughout.
    Constant,
    /// Linear warm-up over `warmup` steps, then cosine decay to `floor`·base at `total` steps.
    WarmupCosine {
        /// Warm-up steps.
        warmup: usize,
        /// Total steps.
        total: usize,
        /// Final rate as a fraction of the base rate.
        floor: f64,
    },
}

impl LrSchedule {
    /// The rate at `step` (0-based) for base rate `base`.
    pub fn rate(&self, base: f64, step: usize) -> f64 {
        match *self {
            LrSchedule::Constant => base,
            LrSchedule::WarmupCosine {
                warmup,
                total,
                floor,
            } => {
                if step < warmup {
                    base * (step + 1) as f64 / warmup as f64
                } else {
                    let span = total.saturating_sub(warmup).max(1) as f64;
                    let t = ((step - warmup) as f64 / span).min(1.0);
                    base * (floor + (1.0 - floor) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
                }
            }
        }
    }
}

/// AdamW over named variables, with optional global-norm clipping. Its moments are named like
/// the parameters, so [`AdamW::state`] / [`AdamW::load_state`] let a run resume exactly.
pub struct AdamW {
    config: AdamWConfig,
    params: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: usize,
    lr: f64,
}

/// What one optimiser step saw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Whether the gradients were scaled down.
    pub clipped: bool,
}

impl AdamW {
    /// An optimiser over every variable of `varmap` (sorted by name).
    pub fn new(varmap: &VarMap, config: AdamWConfig) -> Result<Self> {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("parameter store lock poisoned".into()))?;
        let mut params: Vec<(String, Var)> =
            data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let m = params
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        let v = params
            .iter()
            .map(|(_, v)| v.as_tensor().zeros_like())
            .collect::<Result<Vec<_>>>()?;
        Ok(AdamW {
            config,
            params,
            m,
            v,
            step: 0,
            lr: config.lr,
        })
    }

    /// Steps taken.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// Sets the learning rate for the next steps (a schedule calls this).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// The current learning rate.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// One update from the gradients of `grads` (parameters without a gradient are skipped).
    pub fn step(&mut self, grads: &GradStore) -> Result<StepInfo> {
        let mut sq = 0.0f64;
        for (_, var) in &self.params {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += g
                    .sqr()?
                    .sum_all()?
                    .to_dtype(candle_core::DType::F64)?
                    .to_scalar::<f64>()?;
            }
        }
        let norm = sq.sqrt();
        if !norm.is_finite() {
            return Err(candle_core::Error::Msg(format!(
                "gradient norm is not finite ({norm}); the step was skipped"
            )));
        }
        let scale = match self.config.clip_norm {
            Some(c) if norm > c => c / norm,
            _ => 1.0,
        };
        self.step += 1;
        let c = self.config;
        let t = self.step as i32;
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2 = 1.0 - c.beta2.powi(t);
        for (i, (_, var)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            // Gradients carry the graph they were computed through (back to this step's
            // activations); moments built from them would keep every step's graph alive, so
            // training memory would grow with the step count. Detach first.
            let g = g.detach();
            let g = if scale < 1.0 { (g * scale)? } else { g };
            let m = ((&self.m[i] * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let m_hat = (&m / bc1)?;
            let v_hat = (&v / bc2)?;
            let w = var.as_tensor();
            let decayed = (w * (1.0 - self.lr * c.weight_decay))?;
            let update = (m_hat / (v_hat.sqrt()? + c.eps)?)?;
            var.set(&(decayed - (update * self.lr)?)?)?;
            self.m[i] = m.detach();
            self.v[i] = v.detach();
        }
        Ok(StepInfo {
            grad_norm: norm,
            clipped: scale < 1.0,
        })
    }

    /// The optimiser state as named tensors (`m/<param>`, `v/<param>`) plus the step count.
    pub fn state(&self) -> (HashMap<String, Tensor>, usize) {
        let mut out = HashMap::new();
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.insert(format!("m/{name}"), self.m[i].clone());
            out.insert(format!("v/{name}"), self.v[i].clone());
        }
        (out, self.step)
    }

    /// Restores a state written by [`AdamW::state`]; a missing or mis-shaped moment is an error
    /// naming it.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>, step: usize) -> Result<()> {
        for (i, (name, var)) in self.params.iter().enumerate() {
            for (key, slot) in [
                (format!("m/{name}"), &mut self.m[i]),
                (format!("v/{name}"), &mut self.v[i]),
            ] {
                let t = state.get(&key).ok_or_else(|| {
                    candle_core::Error::Msg(format!("optimiser state: missing tensor '{key}'"))
                })?;
                if t.shape() != var.as_tensor().shape() {
                    return Err(candle_core::Error::Msg(format!(
                        "optimiser state: tensor '{key}' has shape {:?}, expected {:?}",
                        t.shape(),
                        var.as_tensor().shape()
                    )));
                }
                *slot = t
                    .to_device(var.as_tensor().device())?
                    .to_dtype(var.as_tensor().dtype())?;
            }
        }
        self.step = step;
        Ok(())
    }
}

/// Names of the variables of `varmap` whose gradient in `grads` is missing or all zero — a
/// model built on a non-differentiable op would show up here.
pub fn params_without_gradient(varmap: &VarMap, grads: &GradStore) -> Result<Vec<String>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("parameter store lock poisoned".into()))?;
    let mut missing = Vec::new();
    for (name, var) in data.iter() {
        let nonzero = match grads.get(var.as_tensor()) {
            Some(g) => {
                g.abs()?
                    .sum_all()?
                    .to_dtype(candle_core::DType::F64)?
                    .to_scalar::<f64>()?
                    > 0.0
            }
            None => false,
        };
        if !nonzero {
            missing.push(name.clone());
        }
    }
    missing.sort();
    Ok(missing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    #[test]
    fn adamw_first_step_matches_the_formula() {
        // With m̂ = g and v̂ = g² on the first step, the update is lr·g/(|g| + eps) = lr·sign(g)
        // (for |g| ≫ eps), plus decoupled decay w·(1 − lr·wd).
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let w = vm
            .get((2,), "w", candle_nn::Init::Const(1.0), DType::F32, &dev)
            .unwrap();
        let cfg = AdamWConfig {
            lr: 0.1,
            weight_decay: 0.5,
            clip_norm: None,
            ..Default::default()
        };
        let mut opt = AdamW::new(&vm, cfg).unwrap();
        let target = Tensor::new(&[3f32, -2.0], &dev).unwrap();
        let loss = (&w - &target).unwrap().sqr().unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let info = opt.step(&grads).unwrap();
        // g = 2(w − t) = (−4, 6): norm √52.
        assert!((info.grad_norm - 52f64.sqrt()).abs() < 1e-5);
        let got = vm.all_vars()[0].as_tensor().to_vec1::<f32>().unwrap();
        let want = [1.0 * (1.0 - 0.05) + 0.1, 1.0 * (1.0 - 0.05) - 0.1];
        for (g, w) in got.iter().zip(want) {
            assert!((*g as f64 - w).abs() < 1e-5, "{got:?}");
        }
    }

    #[test]
    fn moments_do_not_keep_the_graph_of_earlier_steps() {
        // Some backward rules return gradients that still track the graph they were built
        // through (the outer policy's did); moments kept across steps must not, or every
        // step's activations stay alive — outer-policy training memory grew by ~7 MB per step
        // before this was fixed. Here the gradient is made to track the variable on purpose.
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let w = vm
            .get((3,), "w", candle_nn::Init::Const(0.5), DType::F32, &dev)
            .unwrap();
        let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
        for _ in 0..3 {
            let loss = w.sqr().unwrap().sum_all().unwrap();
            let mut grads = loss.backward().unwrap();
            let tracked = (&w * 2.0).unwrap();
            assert!(tracked.track_op());
            grads.insert(&w, tracked);
            opt.step(&grads).unwrap();
            for (name, t) in opt.state().0 {
                assert!(!t.track_op(), "{name} tracks the graph");
            }
        }
    }

    #[test]
    fn clipping_scales_the_gradient() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let w = vm
            .get((1,), "w", candle_nn::Init::Const(0.0), DType::F32, &dev)
            .unwrap();
        let cfg = AdamWConfig {
            lr: 0.1,
            weight_decay: 0.0,
            clip_norm: Some(1.0),
            beta1: 0.0,
            beta2: 0.0,
            eps: 0.0,
        };
        let mut opt = AdamW::new(&vm, cfg).unwrap();
        let loss = (&w * 100.0).unwrap().sum_all().unwrap();
        let info = opt.step(&loss.backward().unwrap()).unwrap();
        assert!(info.clipped && (info.grad_norm - 100.0).abs() < 1e-4);
        let (state, step) = opt.state();
        assert_eq!(step, 1);
        // With β1 = 0 the first moment is the clipped gradient, 1.0.
        assert_eq!(state["m/w"].to_vec1::<f32>().unwrap(), vec![1.0]);
        let mut opt2 = AdamW::new(&vm, cfg).unwrap();
        opt2.load_state(&state, step).unwrap();
        assert_eq!(opt2.steps(), 1);
        let mut bad = state.clone();
        bad.remove("v/w");
        assert!(
            opt2.load_state(&bad, 1)
                .unwrap_err()
                .to_string()
                .contains("'v/w'")
        );
    }

    #[test]
    fn warmup_cosine_schedule() {
        let s = LrSchedule::WarmupCosine {
            warmup: 10,
            total: 110,
            floor: 0.1,
        };
        assert!((s.rate(1.0, 0) - 0.1).abs() < 1e-12);
        assert!((s.rate(1.0, 9) - 1.0).abs() < 1e-12);
        assert!((s.rate(1.0, 60) - 0.55).abs() < 1e-12);
        assert!((s.rate(1.0, 110) - 0.1).abs() < 1e-12);
        assert_eq!(LrSchedule::Constant.rate(0.3, 1000), 0.3);
    }
}
