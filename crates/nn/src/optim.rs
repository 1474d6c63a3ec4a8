//! AdamW with global-norm gradient clipping, learning-rate schedules, and a check that every
//! parameter receives a gradient.

use std::collections::HashMap;

use candle_core::{
    CpuStorage, DType, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var, backprop::GradStore,
};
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
    ///
    /// On contiguous f32 CPU tensors the moments and the parameter are updated in place, three
    /// passes per parameter tensor and no allocation ([`InPlace`]); elsewhere with candle's
    /// element-wise operations. Both compute the same update (a test checks it).
    pub fn step(&mut self, grads: &GradStore) -> Result<StepInfo> {
        self.step_with(grads, true)
    }

    /// [`AdamW::step`], with the in-place kernels allowed or not (the tests compare the two).
    fn step_with(&mut self, grads: &GradStore, in_place: bool) -> Result<StepInfo> {
        let mut sq = 0.0f64;
        for (_, var) in &self.params {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += squared_norm(g)?;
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
        let kernel = InPlace {
            beta1: c.beta1 as f32,
            beta2: c.beta2 as f32,
            scale: scale as f32,
            lr: self.lr as f32,
            decay: (1.0 - self.lr * c.weight_decay) as f32,
            bc1: bc1 as f32,
            bc2: bc2 as f32,
            eps: c.eps as f32,
        };
        for (i, (_, var)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let w = var.as_tensor();
            if in_place
                && [w, g, &self.m[i], &self.v[i]]
                    .iter()
                    .all(|t| t.device().is_cpu() && t.dtype() == DType::F32 && t.is_contiguous())
            {
                self.m[i].inplace_op2(g, &FirstMoment(kernel))?;
                self.v[i].inplace_op2(g, &SecondMoment(kernel))?;
                w.inplace_op3(&self.m[i], &self.v[i], &kernel)?;
                continue;
            }
            // Gradients carry the graph they were computed through (back to this step's
            // activations); moments built from them would keep every step's graph alive, so
            // training memory would grow with the step count. Detach first.
            let g = g.detach();
            let g = if scale < 1.0 { (g * scale)? } else { g };
            let m = ((&self.m[i] * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            let v = ((&self.v[i] * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let m_hat = (&m / bc1)?;
            let v_hat = (&v / bc2)?;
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
    pub fn state(&self) -> Result<(HashMap<String, Tensor>, usize)> {
        let mut out = HashMap::new();
        for (i, (name, _)) in self.params.iter().enumerate() {
            // Copies: the step updates the moments in place.
            out.insert(format!("m/{name}"), self.m[i].copy()?);
            out.insert(format!("v/{name}"), self.v[i].copy()?);
        }
        Ok((out, self.step))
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
                // A copy of its own: the step updates the moments in place.
                *slot = t
                    .to_device(var.as_tensor().device())?
                    .to_dtype(var.as_tensor().dtype())?
                    .copy()?;
            }
        }
        self.step = step;
        Ok(())
    }
}

/// Σ g² over a gradient, in f64 (one pass on a contiguous f32 CPU tensor).
fn squared_norm(g: &Tensor) -> Result<f64> {
    if g.device().is_cpu() && g.dtype() == DType::F32 && g.is_contiguous() {
        let (storage, layout) = g.storage_and_layout();
        if let (candle_core::Storage::Cpu(CpuStorage::F32(data)), Some((a, b))) =
            (&*storage, layout.contiguous_offsets())
        {
            return Ok(data[a..b]
                .iter()
                .map(|&x| f64::from(x) * f64::from(x))
                .sum());
        }
    }
    g.sqr()?.sum_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()
}

/// One AdamW step's constants, and the in-place parameter update
/// `w ← w·(1 − lr·wd) − lr · (m / bc1) / (sqrt(v / bc2) + eps)` from the updated moments.
#[derive(Clone, Copy, Debug)]
struct InPlace {
    beta1: f32,
    beta2: f32,
    /// Clipping factor applied to the gradient.
    scale: f32,
    lr: f32,
    /// 1 − lr · weight decay.
    decay: f32,
    bc1: f32,
    bc2: f32,
    eps: f32,
}

/// `m ← β₁ m + (1 − β₁) s g` in place.
struct FirstMoment(InPlace);

/// `v ← β₂ v + (1 − β₂) (s g)²` in place.
struct SecondMoment(InPlace);

/// The destination's and the sources' f32 data, all contiguous and of one length.
fn slices<'a, const N: usize>(
    what: &str,
    dst: &'a mut CpuStorage,
    dl: &Layout,
    srcs: [(&'a CpuStorage, &Layout); N],
) -> Result<(&'a mut [f32], [&'a [f32]; N])> {
    let bad =
        || candle_core::Error::Msg(format!("{what}: contiguous f32 tensors of one size only"));
    let (CpuStorage::F32(d), Some((a, b))) = (dst, dl.contiguous_offsets()) else {
        return Err(bad());
    };
    let d = &mut d[a..b];
    let mut out: [&[f32]; N] = [&[]; N];
    for (slot, (s, l)) in out.iter_mut().zip(srcs) {
        let (CpuStorage::F32(s), Some((a, b))) = (s, l.contiguous_offsets()) else {
            return Err(bad());
        };
        if b - a != d.len() {
            return Err(bad());
        }
        *slot = &s[a..b];
    }
    Ok((d, out))
}

impl InplaceOp2 for FirstMoment {
    fn name(&self) -> &'static str {
        "nestdex-adamw-first-moment"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let (m, [g]) = slices("adamw", s1, l1, [(s2, l2)])?;
        let (b, k) = (self.0.beta1, (1.0 - self.0.beta1) * self.0.scale);
        for (m, &g) in m.iter_mut().zip(g) {
            *m = b * *m + k * g;
        }
        Ok(())
    }
}

impl InplaceOp2 for SecondMoment {
    fn name(&self) -> &'static str {
        "nestdex-adamw-second-moment"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let (v, [g]) = slices("adamw", s1, l1, [(s2, l2)])?;
        let (b, k, s) = (self.0.beta2, 1.0 - self.0.beta2, self.0.scale);
        for (v, &g) in v.iter_mut().zip(g) {
            let g = s * g;
            *v = b * *v + k * g * g;
        }
        Ok(())
    }
}

impl InplaceOp3 for InPlace {
    fn name(&self) -> &'static str {
        "nestdex-adamw-update"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        let (w, [m, v]) = slices("adamw", s1, l1, [(s2, l2), (s3, l3)])?;
        for ((w, &m), &v) in w.iter_mut().zip(m).zip(v) {
            let update = (m / self.bc1) / ((v / self.bc2).sqrt() + self.eps);
            *w = *w * self.decay - update * self.lr;
        }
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
            for (name, t) in opt.state().unwrap().0 {
                assert!(!t.track_op(), "{name} tracks the graph");
            }
        }
    }

    /// The in-place kernels and candle's element-wise operations give the same parameters and
    /// moments over several steps with decay, bias correction and clipping all active, and the
    /// state handed out is a copy that later steps do not change.
    #[test]
    fn in_place_step_matches_the_composite_one() {
        let dev = Device::Cpu;
        let cfg = AdamWConfig {
            lr: 0.05,
            weight_decay: 0.1,
            clip_norm: Some(2.0),
            ..Default::default()
        };
        let build = || {
            let vm = VarMap::new();
            let w = vm
                .get((2, 3), "w", candle_nn::Init::Const(0.3), DType::F32, &dev)
                .unwrap();
            let b = vm
                .get(3, "b", candle_nn::Init::Const(-0.2), DType::F32, &dev)
                .unwrap();
            (AdamW::new(&vm, cfg).unwrap(), w, b)
        };
        let (mut fast, wf, bf) = build();
        let (mut slow, ws, bs) = build();
        let x = Tensor::new(&[[1f32, -2.0], [0.5, 3.0], [-1.5, 0.25]], &dev).unwrap();
        let loss = |w: &Tensor, b: &Tensor| {
            (x.matmul(w)
                .unwrap()
                .broadcast_add(b)
                .unwrap()
                .sin()
                .unwrap()
                * 4.0)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let mut kept = None;
        let mut clipped = 0;
        for step in 0..6 {
            let a = fast
                .step_with(&loss(&wf, &bf).backward().unwrap(), true)
                .unwrap();
            let b = slow
                .step_with(&loss(&ws, &bs).backward().unwrap(), false)
                .unwrap();
            assert!((a.grad_norm - b.grad_norm).abs() < 1e-4 * b.grad_norm);
            clipped += usize::from(a.clipped);
            if step == 1 {
                kept = Some(fast.state().unwrap().0["m/w"].to_vec2::<f32>().unwrap());
                assert_eq!(
                    fast.state().unwrap().0["m/w"].to_vec2::<f32>().unwrap(),
                    kept.clone().unwrap()
                );
            }
        }
        assert!(clipped > 0, "clipping never engaged");
        for (f, s) in [(&wf, &ws), (&bf, &bs)] {
            let d = (f - s).unwrap().abs().unwrap().max_all().unwrap();
            assert!(d.to_scalar::<f32>().unwrap() < 1e-5, "{d}");
        }
        let (sf, _) = fast.state().unwrap();
        let (ss, _) = slow.state().unwrap();
        for key in ["m/w", "v/w", "m/b", "v/b"] {
            let d = (&sf[key] - &ss[key])
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap();
            assert!(d.to_scalar::<f32>().unwrap() < 1e-5, "{key}");
        }
        // The state taken at step 2 did not follow the later in-place updates.
        assert_ne!(sf["m/w"].to_vec2::<f32>().unwrap(), kept.unwrap());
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
        let (state, step) = opt.state().unwrap();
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
