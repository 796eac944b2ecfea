//! `weights.safetensors`: the serving copy of a model's weights, written by `hatn train` beside
//! the burn checkpoints, read here without burn (hatnd does not link it). Safetensors, so that
//! outside tools (Python's `safetensors`, numpy, burn's store) read it too: f32 tensors with their
//! shapes, named by the module paths of the burn networks (`sgn.f1_rec.update.input.weight`); a
//! linear layer's weight is `[in, out]` as burn stores it.
//!
//! A directory from before holds `weights.bin` ([`legacy`]) instead: [`WeightFile::load_dir`]
//! still reads it, with one warning saying how to convert it.

pub mod legacy;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context as _;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::model::{LEGACY_WEIGHTS_FILE, WEIGHTS_FILE};

/// Largest tensor accepted (a corrupt length must not allocate gigabytes).
const MAX_VALUES: usize = 1 << 24;
const MAX_NAME: usize = 256;
const MAX_RANK: usize = 4;

/// One named tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

/// All tensors of a weight file, by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WeightFile {
    pub tensors: HashMap<String, NamedTensor>,
    /// Names in insertion order (read: sorted), so errors and rewrites are deterministic.
    pub order: Vec<String>,
}

impl WeightFile {
    pub fn insert(&mut self, name: impl Into<String>, shape: Vec<usize>, values: Vec<f32>) {
        let name = name.into();
        if !self.tensors.contains_key(&name) {
            self.order.push(name.clone());
        }
        self.tensors.insert(name, NamedTensor { shape, values });
    }

    /// Inserts tensor `name` from its little-endian bytes `raw` (the caller checked that they
    /// are `shape`'s count of values), refusing a long name, a non-finite value or a repeat.
    fn insert_checked(
        &mut self,
        name: String,
        shape: Vec<usize>,
        raw: &[u8],
    ) -> anyhow::Result<()> {
        anyhow::ensure!(
            name.len() <= MAX_NAME,
            "tensor name of {} bytes",
            name.len()
        );
        let values: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        anyhow::ensure!(
            values.iter().all(|v| v.is_finite()),
            "tensor {name} holds a non-finite value"
        );
        anyhow::ensure!(
            !self.tensors.contains_key(&name),
            "tensor {name} appears twice"
        );
        self.insert(name, shape, values);
        Ok(())
    }

    /// Takes tensor `name`, which must have exactly `shape`.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> anyhow::Result<Vec<f32>> {
        let t = self
            .tensors
            .remove(name)
            .with_context(|| format!("tensor {name} is missing"))?;
        anyhow::ensure!(
            t.shape == shape,
            "tensor {name} has shape {:?}, the config needs {shape:?}",
            t.shape
        );
        Ok(t.values)
    }

    /// The rows of the `[in, out]` weight `name` (the `out` of a linear layer).
    pub fn out_dim(&self, name: &str) -> anyhow::Result<usize> {
        let t = self
            .tensors
            .get(name)
            .with_context(|| format!("tensor {name} is missing"))?;
        t.shape
            .last()
            .copied()
            .with_context(|| format!("tensor {name} has no dimensions"))
    }

    /// Whether `other` holds the same names, shapes and values, compared bit for bit (so a
    /// `-0.0` or a NaN payload that `==` would let through counts as a difference).
    pub fn same_bits(&self, other: &WeightFile) -> bool {
        self.tensors.len() == other.tensors.len()
            && self.tensors.iter().all(|(name, a)| {
                other.tensors.get(name).is_some_and(|b| {
                    a.shape == b.shape
                        && a.values.len() == b.values.len()
                        && a.values
                            .iter()
                            .zip(&b.values)
                            .all(|(x, y)| x.to_bits() == y.to_bits())
                })
            })
    }

    /// The safetensors bytes: every tensor as F32, no metadata. The crate orders tensors by
    /// name, so the same weights always give the same file.
    pub fn to_safetensors(&self) -> anyhow::Result<Vec<u8>> {
        let raw: Vec<(&str, &[usize], Vec<u8>)> = self
            .order
            .iter()
            .filter_map(|name| {
                let t = self.tensors.get(name)?;
                let bytes = t.values.iter().flat_map(|v| v.to_le_bytes()).collect();
                Some((name.as_str(), t.shape.as_slice(), bytes))
            })
            .collect();
        let views = raw
            .iter()
            .map(|(name, shape, bytes)| {
                TensorView::new(Dtype::F32, shape.to_vec(), bytes)
                    .map(|v| (*name, v))
                    .map_err(|e| anyhow::anyhow!("tensor {name}: {e}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        safetensors::serialize(views, None).map_err(|e| anyhow::anyhow!("{e}"))
    }

    pub fn from_safetensors(bytes: &[u8]) -> anyhow::Result<Self> {
        // A weights.bin renamed, or copied over: say so rather than "header too large".
        anyhow::ensure!(
            !bytes.starts_with(legacy::MAGIC),
            "this is the old {LEGACY_WEIGHTS_FILE} format, not safetensors; convert it with \
             `hatn convert-model`"
        );
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("not a safetensors file ({e})"))?;
        let mut names = st.names();
        names.sort_unstable();
        let mut w = WeightFile::default();
        for name in names {
            let t = st
                .tensor(name)
                .map_err(|e| anyhow::anyhow!("tensor {name}: {e}"))?;
            anyhow::ensure!(
                t.dtype() == Dtype::F32,
                "tensor {name} is {}, not F32",
                t.dtype()
            );
            let shape = t.shape().to_vec();
            anyhow::ensure!(
                shape.len() <= MAX_RANK,
                "tensor {name}: rank {}",
                shape.len()
            );
            // The crate has checked that the data is exactly the shape's bytes.
            anyhow::ensure!(
                t.data().len() / 4 <= MAX_VALUES,
                "tensor {name}: shape {shape:?} too large"
            );
            w.insert_checked(name.to_owned(), shape, t.data())?;
        }
        Ok(w)
    }

    /// Writes `path` as safetensors.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = self
            .to_safetensors()
            .with_context(|| format!("writing {}", path.display()))?;
        std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
    }

    /// Reads the safetensors file `path`.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_safetensors(&bytes).with_context(|| format!("reading {}", path.display()))
    }

    /// Reads the old-format file `path` ([`legacy`]).
    pub fn load_legacy(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        legacy::from_bytes(&bytes).with_context(|| format!("reading {}", path.display()))
    }

    /// The weights of model directory `dir` and the file they came from: its
    /// `weights.safetensors`, or, in a directory from
    /// before that has only `weights.bin`, that file, with a warning (once per directory and
    /// process) saying how to convert it. An upgrade of hatn should not stop a deployment that
    /// serves an old directory; the warning tells its integrator the one command to run.
    pub fn load_dir(dir: &Path) -> anyhow::Result<(Self, PathBuf)> {
        let path = dir.join(WEIGHTS_FILE);
        let legacy = dir.join(LEGACY_WEIGHTS_FILE);
        if path.exists() || !legacy.exists() {
            return Ok((Self::load(&path)?, path));
        }
        let w = Self::load_legacy(&legacy)?;
        static WARNED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
        let mut warned = WARNED.lock().unwrap_or_else(|e| e.into_inner());
        if !warned.contains(&legacy) {
            tracing::warn!(
                "{}: weights in the old {LEGACY_WEIGHTS_FILE} format, read for now; convert the \
                 directory with `hatn convert-model {}` (writes {WEIGHTS_FILE})",
                legacy.display(),
                dir.display()
            );
            warned.push(legacy.clone());
        }
        Ok((w, legacy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> WeightFile {
        let mut w = WeightFile::default();
        w.insert(
            "a.weight",
            vec![2, 3],
            vec![1.0, -0.0, 3.5e-30, 4.0, 5.0, 6.0],
        );
        w.insert("a.bias", vec![3], vec![0.5, -0.5, 0.0]);
        w
    }

    #[test]
    fn safetensors_round_trip_bit_for_bit() {
        let w = sample();
        let bytes = w.to_safetensors().expect("serialising");
        let back = WeightFile::from_safetensors(&bytes).expect("reading back");
        assert!(back.same_bits(&w));
        // Deterministic: the same weights give the same bytes.
        assert_eq!(back.to_safetensors().ok(), Some(bytes));
        let mut other = sample();
        other.insert("a.bias", vec![3], vec![0.5, -0.5, -0.0]);
        assert!(!other.same_bits(&w), "-0.0 and 0.0 differ bit for bit");
    }

    #[test]
    fn refuses_corrupt_files_with_one_line() {
        let bytes = sample().to_safetensors().expect("serialising");
        for cut in [0, 7, 8, 20, bytes.len() - 1] {
            let e = WeightFile::from_safetensors(&bytes[..cut]).expect_err("truncated");
            assert!(!format!("{e:#}").contains('\n'), "{e:#}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(WeightFile::from_safetensors(&longer).is_err());
        let mut bad_json = bytes.clone();
        bad_json[8] = b'[';
        assert!(WeightFile::from_safetensors(&bad_json).is_err());
        let old = legacy::to_bytes(&sample());
        let e = WeightFile::from_safetensors(&old).expect_err("the old format");
        assert!(format!("{e}").contains("hatn convert-model"), "{e}");
    }

    #[test]
    fn refuses_other_dtypes_and_non_finite_values() {
        let data = [0u8; 4];
        let f16 = TensorView::new(Dtype::F16, vec![2], &data).expect("a view");
        let bytes = safetensors::serialize([("x", f16)], None).expect("serialising");
        let e = WeightFile::from_safetensors(&bytes).expect_err("F16");
        assert!(format!("{e}").contains("not F32"), "{e}");
        let mut w = WeightFile::default();
        w.insert("x", vec![1], vec![f32::NAN]);
        let bytes = w.to_safetensors().expect("serialising");
        assert!(WeightFile::from_safetensors(&bytes).is_err());
    }
}
