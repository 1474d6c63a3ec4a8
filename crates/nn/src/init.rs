//! Seeded, order-independent parameter initialisation for candle `VarBuilder`s.

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};

pub use nestdex_core::rng::SplitMix64;

/// FNV-1a hash of a name, to derive a per-parameter seed.
fn fnv1a(name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Values for one parameter drawn from candle's `Init` hint with a generator seeded by
/// (seed, name), so the result does not depend on the order parameters are created in.
pub fn init_values(init: &Init, shape: &Shape, seed: u64, name: &str) -> Vec<f32> {
    let n = shape.elem_count();
    let mut rng = SplitMix64::new(seed ^ fnv1a(name));
    match *init {
        Init::Const(v) => vec![v as f32; n],
        Init::Randn { mean, stdev } => (0..n)
            .map(|_| (mean + stdev * rng.normal()) as f32)
            .collect(),
        Init::Uniform { lo, up } => (0..n)
            .map(|_| (lo + (up - lo) * rng.uniform()) as f32)
            .collect(),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            let fan = fan.for_shape(shape).max(1) as f64;
            let std = non_linearity.gain() / fan.sqrt();
            match dist {
                candle_nn::init::NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    (0..n)
                        .map(|_| (bound * (2.0 * rng.uniform() - 1.0)) as f32)
                        .collect()
                }
                candle_nn::init::NormalOrUniform::Normal => {
                    (0..n).map(|_| (std * rng.normal()) as f32).collect()
                }
            }
        }
    }
}

/// A `VarMap` backend whose new variables are initialised from a seed (candle's CPU generator
/// cannot be seeded); existing variables are returned as they are, with a shape check.
struct SeededVarMap {
    varmap: VarMap,
    seed: u64,
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("parameter store lock poisoned".into()))?;
        if let Some(var) = data.get(name) {
            let t = var.as_tensor();
            if t.shape() != &s {
                return Err(candle_core::Error::Msg(format!(
                    "parameter '{name}': shape {:?} does not match the expected {:?}",
                    t.shape(),
                    s
                )));
            }
            return Ok(t.clone());
        }
        let values = init_values(&h, &s, self.seed, name);
        let t = Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("parameter store lock poisoned".into()))?;
        data.get(name)
            .map(|v| v.as_tensor().clone())
            .ok_or_else(|| candle_core::Error::Msg(format!("no parameter '{name}'")))
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap
            .data()
            .lock()
            .map(|d| d.contains_key(name))
            .unwrap_or(false)
    }
}

/// A `VarBuilder` that creates trainable variables in `varmap`, initialised from `seed`.
pub fn seeded_builder(
    varmap: &VarMap,
    seed: u64,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    let backend: Box<dyn SimpleBackend> = Box::new(SeededVarMap {
        varmap: varmap.clone(),
        seed,
    });
    VarBuilder::from_backend(backend, dtype, device.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_parameters_in_any_order() {
        let dev = Device::Cpu;
        let a = VarMap::new();
        let vb = seeded_builder(&a, 7, DType::F32, &dev);
        let x = vb
            .get_with_hints(
                (3, 4),
                "layer.weight",
                candle_nn::init::DEFAULT_KAIMING_UNIFORM,
            )
            .unwrap();
        let y = vb
            .get_with_hints(5, "layer.bias", Init::Uniform { lo: -0.1, up: 0.1 })
            .unwrap();
        let b = VarMap::new();
        let vb2 = seeded_builder(&b, 7, DType::F32, &dev);
        let y2 = vb2
            .get_with_hints(5, "layer.bias", Init::Uniform { lo: -0.1, up: 0.1 })
            .unwrap();
        let x2 = vb2
            .get_with_hints(
                (3, 4),
                "layer.weight",
                candle_nn::init::DEFAULT_KAIMING_UNIFORM,
            )
            .unwrap();
        assert_eq!(x.to_vec2::<f32>().unwrap(), x2.to_vec2::<f32>().unwrap());
        assert_eq!(y.to_vec1::<f32>().unwrap(), y2.to_vec1::<f32>().unwrap());
        let c = VarMap::new();
        let z = seeded_builder(&c, 8, DType::F32, &dev)
            .get_with_hints(
                (3, 4),
                "layer.weight",
                candle_nn::init::DEFAULT_KAIMING_UNIFORM,
            )
            .unwrap();
        assert_ne!(x.to_vec2::<f32>().unwrap(), z.to_vec2::<f32>().unwrap());
        // Kaiming uniform (ReLU gain √2) bound for fan-in 4: √3·√2/√4.
        let bound = 3f64.sqrt() * 2f64.sqrt() / 2.0;
        let vals = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(vals.iter().all(|v| (*v as f64).abs() <= bound));
        assert!(vals.iter().any(|v| (*v as f64).abs() > 0.5 * bound));
        assert_eq!(a.all_vars().len(), 2);
    }
}
