//! Saving and restoring Adam's state (step count and moments), so that a resumed run continues
//! with exactly the optimiser it stopped with.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};

use super::{Adam, Moments};
use crate::{Error, Result, use_fused};

impl Adam {
    /// Writes the step count and every variable's moments (`m.{i}`, `v.{i}` in slot order) to a
    /// safetensors file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        map.insert(
            "steps".into(),
            Tensor::from_vec(vec![self.steps as i64], 1, &Device::Cpu)?,
        );
        for (i, slot) in self.slots.iter().enumerate() {
            let shape = slot.var.dims().to_vec();
            let (m, v) = match &slot.state {
                None => continue,
                Some(Moments::Cpu { m, v }) => (
                    Tensor::from_slice(m, shape.as_slice(), &Device::Cpu)?,
                    Tensor::from_slice(v, shape.as_slice(), &Device::Cpu)?,
                ),
                Some(Moments::Tensor { m, v }) => {
                    (m.to_device(&Device::Cpu)?, v.to_device(&Device::Cpu)?)
                }
            };
            map.insert(format!("m.{i}"), m);
            map.insert(format!("v.{i}"), v);
        }
        let path = path.as_ref();
        candle_core::safetensors::save(&map, path).map_err(|e| Error::at_file(path, true, e))
    }

    /// Restores what [`Adam::save`] wrote for an optimiser over the same variables; on a mismatch
    /// nothing changes and the error names the tensor.
    pub fn load(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let map = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| Error::at_file(path, false, e))?;
        let names = || {
            let mut k: Vec<&String> = map.keys().collect();
            k.sort();
            k.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
        };
        let steps = map.get("steps").ok_or_else(|| Error::MissingTensor {
            file: file.clone(),
            name: "steps".into(),
            available: names(),
        })?;
        let steps = steps.to_dtype(DType::I64)?.to_vec1::<i64>()?;
        let mut restored = Vec::with_capacity(self.slots.len());
        for (i, slot) in self.slots.iter().enumerate() {
            let (m, v) = (map.get(&format!("m.{i}")), map.get(&format!("v.{i}")));
            let state = match (m, v) {
                (None, None) => None,
                (Some(m), Some(v)) => {
                    for (name, t) in [(format!("m.{i}"), m), (format!("v.{i}"), v)] {
                        if t.dims() != slot.var.dims() {
                            return Err(Error::ShapeMismatch {
                                file,
                                name,
                                expected: slot.var.dims().to_vec(),
                                found: t.dims().to_vec(),
                            });
                        }
                    }
                    Some(if use_fused(slot.var.as_tensor()) {
                        Moments::Cpu {
                            m: m.flatten_all()?.to_dtype(DType::F32)?.to_vec1()?,
                            v: v.flatten_all()?.to_dtype(DType::F32)?.to_vec1()?,
                        }
                    } else {
                        let device = slot.var.device();
                        Moments::Tensor {
                            m: m.to_dtype(slot.var.dtype())?.to_device(device)?,
                            v: v.to_dtype(slot.var.dtype())?.to_device(device)?,
                        }
                    })
                }
                _ => {
                    return Err(Error::MissingTensor {
                        file,
                        name: format!("m.{i} / v.{i}"),
                        available: names(),
                    });
                }
            };
            restored.push(state);
        }
        let expected = 1 + 2 * restored.iter().filter(|s| s.is_some()).count();
        if map.len() != expected {
            let extra = map
                .keys()
                .find(|k| {
                    *k != "steps"
                        && k.split_once('.')
                            .and_then(|(_, i)| i.parse::<usize>().ok())
                            .is_none_or(|i| i >= self.slots.len())
                })
                .cloned()
                .unwrap_or_default();
            return Err(Error::UnexpectedTensor {
                file,
                name: extra,
                expected: format!("steps and m.i / v.i for i < {}", self.slots.len()),
            });
        }
        self.steps = steps.first().copied().unwrap_or(0).max(0) as u64;
        for (slot, state) in self.slots.iter_mut().zip(restored) {
            slot.state = state;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Var;

    fn setup() -> (Var, Adam) {
        let var =
            Var::from_tensor(&Tensor::new(&[1.0f32, -2.0, 3.0], &Device::Cpu).unwrap()).unwrap();
        let adam = Adam::plain(vec![var.clone()], crate::AdamConfig::with_lr(0.1)).unwrap();
        (var, adam)
    }

    fn step(var: &Var, adam: &mut Adam) {
        let loss = var.as_tensor().sqr().unwrap().sum_all().unwrap();
        adam.backward_step(&loss).unwrap();
    }

    #[test]
    fn resumed_adam_continues_like_the_original() {
        let dir = std::env::temp_dir().join(format!("loop-nn-adam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("adam.safetensors");
        let (var, mut adam) = setup();
        for _ in 0..3 {
            step(&var, &mut adam);
        }
        adam.save(&path).unwrap();
        let (var2, mut adam2) = setup();
        var2.set(var.as_tensor()).unwrap();
        adam2.load(&path).unwrap();
        assert_eq!(adam2.steps(), 3);
        for _ in 0..3 {
            step(&var, &mut adam);
            step(&var2, &mut adam2);
        }
        assert_eq!(
            var.as_tensor().to_vec1::<f32>().unwrap(),
            var2.as_tensor().to_vec1::<f32>().unwrap(),
            "moments and bias correction survive the round trip"
        );
        // An optimiser over other variables refuses the file.
        let other = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0], &Device::Cpu).unwrap()).unwrap();
        let mut wrong = Adam::plain(vec![other], crate::AdamConfig::default()).unwrap();
        let err = wrong.load(&path).unwrap_err().to_string();
        assert!(err.contains("m.0"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
