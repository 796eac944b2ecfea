//! The served weights on disk: `weights.safetensors` written by `Hatn::save` loads back bit for
//! bit, a directory from before (`weights.bin` only) still loads and converts with
//! `hatn convert-model` to the same bits, a damaged file is refused with one line, and numpy
//! alone (no hatn code) reads the file to the same values.

use std::path::Path;
use std::process::Command;

use hatn_core::learned::LearnedModel;
use hatn_core::learned::model::{LEGACY_WEIGHTS_FILE, WEIGHTS_FILE};
use hatn_core::learned::weights::{WeightFile, legacy};
use hatn_model::{CpuBackend, Hatn, HatnConfig};

/// A saved tiny model (with a linear fallback, so every kind of tensor is there) in a temporary
/// directory, and the weights it was saved from.
fn saved_model() -> (tempfile::TempDir, WeightFile) {
    let _turn = super::model::DEVICE_RNG
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let mut config = HatnConfig::tiny();
    config.edn.linear = true;
    let mut model = Hatn::new(config, CpuBackend::Flex.device());
    let q = 2 * hatn_types::T_F;
    let rows = hatn_types::T_H * hatn_core::learned::features::EDN_IN;
    // Values with every bit pattern class a float has (negative zero, subnormal, large).
    let weight = (0..rows * q)
        .map(|i| match i % 4 {
            0 => -0.0,
            1 => 1.0e-40,
            2 => 3.0e30,
            _ => i as f32 * -0.125,
        })
        .collect();
    model.linear = Some((weight, vec![0.25; q]));
    model.save(dir.path()).expect("saving");
    let w = model.weight_file().expect("exporting");
    (dir, w)
}

/// The first line of what `LearnedModel::load` says about `dir`, checked to be the only one.
fn load_error(dir: &Path) -> String {
    let e = LearnedModel::load(dir).expect_err("refused");
    let line = format!("{e:#}");
    assert!(!line.contains('\n'), "more than one line: {line}");
    line
}

#[test]
fn safetensors_weights_load_back_bit_for_bit() {
    let (dir, w) = saved_model();
    assert!(dir.path().join(WEIGHTS_FILE).exists());
    assert!(!dir.path().join(LEGACY_WEIGHTS_FILE).exists());
    let (back, path) = WeightFile::load_dir(dir.path()).expect("reading");
    assert_eq!(path, dir.path().join(WEIGHTS_FILE));
    assert!(
        back.same_bits(&w),
        "the file differs from the saved weights"
    );
    LearnedModel::load(dir.path()).expect("the directory serves");
}

#[test]
fn a_directory_from_before_loads_and_converts_to_the_same_bits() {
    let (dir, w) = saved_model();
    let model = |d: &Path| LearnedModel::load(d).expect("loads");
    let served = model(dir.path());
    // The directory as `hatn train` wrote it before: weights.bin only.
    std::fs::remove_file(dir.path().join(WEIGHTS_FILE)).expect("removing");
    std::fs::write(dir.path().join(LEGACY_WEIGHTS_FILE), legacy::to_bytes(&w)).expect("writing");
    let (old, path) = WeightFile::load_dir(dir.path()).expect("the old file loads");
    assert_eq!(path, dir.path().join(LEGACY_WEIGHTS_FILE));
    assert!(old.same_bits(&w));
    let from_old = model(dir.path());
    assert_eq!(format!("{:?}", from_old.edn), format!("{:?}", served.edn));
    assert_eq!(format!("{:?}", from_old.sgn), format!("{:?}", served.sgn));

    let line = hatn::cli::convert_model::convert(dir.path(), false).expect("converting");
    assert!(line.contains("same bits"), "{line}");
    assert!(!dir.path().join(LEGACY_WEIGHTS_FILE).exists(), "{line}");
    let (new, path) = WeightFile::load_dir(dir.path()).expect("the new file loads");
    assert_eq!(path, dir.path().join(WEIGHTS_FILE));
    assert!(new.same_bits(&w));
    // Converting again has nothing to do; a second, different copy is refused.
    let again = hatn::cli::convert_model::convert(dir.path(), false).expect("idempotent");
    assert!(again.contains("nothing to convert"), "{again}");
    let mut other = w.clone();
    let name = other.order[0].clone();
    if let Some(t) = other.tensors.get_mut(&name) {
        t.values[0] += 1.0;
    }
    std::fs::write(
        dir.path().join(LEGACY_WEIGHTS_FILE),
        legacy::to_bytes(&other),
    )
    .expect("writing");
    let e = hatn::cli::convert_model::convert(dir.path(), true).expect_err("different weights");
    assert!(format!("{e:#}").contains("different weights"), "{e:#}");
}

#[test]
fn damaged_weights_are_refused_with_one_line() {
    let (dir, _) = saved_model();
    let path = dir.path().join(WEIGHTS_FILE);
    let good = std::fs::read(&path).expect("reading");
    let header = u64::from_le_bytes(good[..8].try_into().expect("8 bytes")) as usize;
    let mut flipped_header = good.clone();
    flipped_header[8 + header / 2] ^= 0x55;
    let mut wrong_shape = good.clone();
    // A shape made one larger: the header no longer covers the data.
    let text = String::from_utf8_lossy(&good[8..8 + header]).into_owned();
    let at = text.find("\"shape\":[").expect("a shape") + "\"shape\":[".len();
    let digit = at
        + text[at..]
            .find(|c: char| c.is_ascii_digit())
            .expect("a dimension");
    if wrong_shape[8 + digit] < b'9' {
        wrong_shape[8 + digit] += 1;
    } else {
        wrong_shape[8 + digit] -= 1;
    }
    let cases: [(&str, &[u8]); 6] = [
        ("empty", &[]),
        ("truncated header", &good[..12]),
        ("truncated data", &good[..good.len() - 3]),
        ("damaged header", &flipped_header),
        ("wrong shape", &wrong_shape),
        ("old format", &b"HATNWTS1\x01"[..]),
    ];
    for (what, bytes) in cases {
        std::fs::write(&path, bytes).expect("writing");
        let line = load_error(dir.path());
        assert!(line.contains(WEIGHTS_FILE), "{what}: {line}");
    }
    std::fs::remove_file(&path).expect("removing");
    let line = load_error(dir.path());
    assert!(line.contains(WEIGHTS_FILE), "missing: {line}");
}

/// numpy alone, from the layout the format documents (8-byte little-endian header length, JSON
/// header, raw little-endian data), reads the names, shapes and values hatn wrote.
const NUMPY_READER: &str = r#"
import json, struct, sys
import numpy as np
raw = open(sys.argv[1], "rb").read()
(n,) = struct.unpack("<Q", raw[:8])
header = json.loads(raw[8:8 + n])
header.pop("__metadata__", None)
data = raw[8 + n:]
out = {}
for name, info in header.items():
    assert info["dtype"] == "F32", info
    start, end = info["data_offsets"]
    a = np.frombuffer(data[start:end], dtype="<f4").reshape(info["shape"])
    out[name] = {"shape": list(a.shape), "values": [float(v) for v in a.ravel()]}
print(json.dumps(out))
"#;

#[test]
fn numpy_reads_the_weights_as_written() {
    let (dir, w) = saved_model();
    let out = match Command::new("python3")
        .arg("-c")
        .arg(NUMPY_READER)
        .arg(dir.path().join(WEIGHTS_FILE))
        .output()
    {
        Ok(o) if o.status.success() => o,
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'numpy'") => {
            skip("python3 has no numpy");
            return;
        }
        Ok(o) => panic!(
            "the numpy reader failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => {
            skip(&format!("python3 not found ({e})"));
            return;
        }
    };
    let read: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&out.stdout).expect("the reader's JSON");
    let mut from_numpy = WeightFile::default();
    for (name, t) in read {
        let shape = t["shape"]
            .as_array()
            .expect("a shape")
            .iter()
            .map(|d| d.as_u64().expect("a dimension") as usize)
            .collect();
        // Python's float of an f32 is exact, so the cast back restores its bits.
        let values = t["values"]
            .as_array()
            .expect("values")
            .iter()
            .map(|v| v.as_f64().expect("a number") as f32)
            .collect();
        from_numpy.insert(name, shape, values);
    }
    assert!(from_numpy.same_bits(&w), "numpy read other tensors");
}

/// A SKIP line on the real stderr: libtest captures `eprintln!` of passing tests.
fn skip(why: &str) {
    use std::io::Write as _;
    let _ = writeln!(
        std::io::stderr(),
        "SKIP numpy_reads_the_weights_as_written: {why}"
    );
}

/// The built-in model (compiled into `hatn demo`) is served from safetensors, not from a file
/// of before.
#[test]
fn the_built_in_model_is_safetensors() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/sim-intersection");
    let (_, path) = WeightFile::load_dir(&dir).expect("the built-in weights");
    assert_eq!(path, dir.join(WEIGHTS_FILE));
    assert!(!dir.join(LEGACY_WEIGHTS_FILE).exists());
    LearnedModel::load(&dir).expect("the built-in model loads");
}
