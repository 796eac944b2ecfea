//! `weights.bin`, the weight format of the project's own that model directories held before
//! `weights.safetensors`: read so that a directory from before still serves (and converts with
//! `hatn convert-model`), written only so tests can make such a directory.
//!
//! Layout, little-endian: the 8-byte magic [`MAGIC`], a `u32` tensor count, then per tensor a
//! `u32` name length, the UTF-8 name, a `u32` rank, `rank` `u32` dimensions and the `f32` values
//! in row-major order.

use anyhow::Context as _;

use super::{MAX_NAME, MAX_RANK, MAX_VALUES, WeightFile};

pub const MAGIC: &[u8; 8] = b"HATNWTS1";

pub fn to_bytes(w: &WeightFile) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(w.order.len() as u32).to_le_bytes());
    for name in &w.order {
        let t = &w.tensors[name];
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

pub fn from_bytes(bytes: &[u8]) -> anyhow::Result<WeightFile> {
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
        w.insert_checked(name, shape, raw)?;
    }
    anyhow::ensure!(
        r.at == bytes.len(),
        "{} bytes after the last tensor",
        bytes.len() - r.at
    );
    Ok(w)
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
        assert_eq!(from_bytes(&to_bytes(&w)).ok(), Some(w));
    }

    #[test]
    fn refuses_truncated_and_trailing_bytes() {
        let bytes = to_bytes(&sample());
        for cut in [0, 7, 12, bytes.len() - 1] {
            assert!(from_bytes(&bytes[..cut]).is_err(), "cut {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(from_bytes(&longer).is_err());
    }

    #[test]
    fn refuses_huge_shapes_and_wrong_takes() {
        let mut w = WeightFile::default();
        w.insert("x", vec![1 << 16, 1 << 16], Vec::new());
        assert!(from_bytes(&to_bytes(&w)).is_err());
        let mut s = sample();
        assert!(s.take("a.weight", &[3, 2]).is_err());
        assert!(s.take("nope", &[1]).is_err());
        assert!(s.take("a.bias", &[3]).is_ok());
    }
}
