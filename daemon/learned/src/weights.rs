//! `weights.bin`: the serving copy of a model's weights, written by `hatn train` beside the burn
//! checkpoints, read here without burn (hatnd does not link it).
//!
//! Layout, little-endian: the 8-byte magic [`MAGIC`], a `u32` tensor count, then per tensor a
//! `u32` name length, the UTF-8 name, a `u32` rank, `rank` `u32` dimensions and the `f32` values
//! in row-major order. Names are the module paths of the burn networks (`sgn.f1_rec.update.
//! input.weight`); a linear layer's weight is `[in, out]` as burn stores it.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context as _;

pub const MAGIC: &[u8; 8] = b"HATNWTS1";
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
    /// Names in file order, so writing is deterministic.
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

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(self.order.len() as u32).to_le_bytes());
        for name in &self.order {
            let t = &self.tensors[name];
            out.extend_from_slice(&(name.len() as u32).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&(t.shape.len() as u32).to_le_bytes());
            for &d in &t.shape {
                out.extend_from_slice(&(d as u32).to_le_bytes());
            }
            for v in &t.values {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> anyhow::Result<Self> {
        let mut r = Reader { bytes, at: 0 };
        anyhow::ensure!(
            r.take(MAGIC.len())? == MAGIC,
            "not a HATN weight file (bad magic)"
        );
        let count = r.u32()? as usize;
        let mut w = WeightFile::default();
        for i in 0..count {
            let len = r.u32()? as usize;
            anyhow::ensure!(len <= MAX_NAME, "tensor {i}: name of {len} bytes");
            let name = std::str::from_utf8(r.take(len)?)
                .with_context(|| format!("tensor {i}: name is not UTF-8"))?
                .to_owned();
            let rank = r.u32()? as usize;
            anyhow::ensure!(rank <= MAX_RANK, "tensor {name}: rank {rank}");
            let mut shape = Vec::with_capacity(rank);
            for _ in 0..rank {
                shape.push(r.u32()? as usize);
            }
            let n = shape
                .iter()
                .try_fold(1usize, |a, &d| a.checked_mul(d))
                .filter(|&n| n <= MAX_VALUES)
                .with_context(|| format!("tensor {name}: shape {shape:?} too large"))?;
            let raw = r.take(4 * n).with_context(|| format!("tensor {name}"))?;
            let values: Vec<f32> = raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            anyhow::ensure!(
                values.iter().all(|v| v.is_finite()),
                "tensor {name} holds a non-finite value"
            );
            anyhow::ensure!(
                !w.tensors.contains_key(&name),
                "tensor {name} appears twice"
            );
            w.insert(name, shape, values);
        }
        anyhow::ensure!(
            r.at == bytes.len(),
            "{} bytes after the last tensor",
            bytes.len() - r.at
        );
        Ok(w)
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        std::fs::write(path, self.to_bytes()).with_context(|| format!("writing {}", path.display()))
    }

    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_bytes(&bytes).with_context(|| format!("reading {}", path.display()))
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> anyhow::Result<&'a [u8]> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .context("the file ends early")?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u32(&mut self) -> anyhow::Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> WeightFile {
        let mut w = WeightFile::default();
        w.insert("a.weight", vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        w.insert("a.bias", vec![3], vec![0.5, -0.5, 0.0]);
        w
    }

    #[test]
    fn round_trips() {
        let w = sample();
        assert_eq!(WeightFile::from_bytes(&w.to_bytes()).ok(), Some(w));
    }

    #[test]
    fn refuses_truncated_and_trailing_bytes() {
        let bytes = sample().to_bytes();
        for cut in [0, 7, 12, bytes.len() - 1] {
            assert!(WeightFile::from_bytes(&bytes[..cut]).is_err(), "cut {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(WeightFile::from_bytes(&longer).is_err());
    }

    #[test]
    fn refuses_huge_shapes_and_wrong_takes() {
        let mut w = WeightFile::default();
        w.insert("x", vec![1 << 16, 1 << 16], Vec::new());
        assert!(WeightFile::from_bytes(&w.to_bytes()).is_err());
        let mut s = sample();
        assert!(s.take("a.weight", &[3, 2]).is_err());
        assert!(s.take("nope", &[1]).is_err());
        assert!(s.take("a.bias", &[3]).is_ok());
    }
}
