//! Writes `weights.safetensors` (the copy hatnd serves) from a model directory's burn
//! checkpoints, for a directory trained before `hatn train` wrote it (one with `weights.bin`
//! converts with `hatn convert-model` instead):
//! `cargo run --release -p hatn-model --example export_weights -- DIR`

use std::path::PathBuf;

use anyhow::Context as _;
use hatn_model::model::WEIGHTS_FILE;
use hatn_model::{CpuBackend, Hatn};

fn main() -> anyhow::Result<()> {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .context("usage: export_weights MODEL_DIR")?;
    let model = Hatn::load(&dir, CpuBackend::Flex.device())?;
    model.weight_file()?.save(&dir.join(WEIGHTS_FILE))?;
    println!("wrote {}", dir.join(WEIGHTS_FILE).display());
    Ok(())
}
