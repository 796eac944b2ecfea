//! `hatn convert-model DIR`: rewrites a model directory from before (`weights.bin`, the
//! project's own format) with `weights.safetensors`. The weights must fit the directory's
//! config, the new file must read back to the same tensors bit for bit, and only then is
//! `weights.bin` removed (kept with `--keep-old`, for a hatn from before, which reads only it).

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use hatn_core::learned::model::{CONFIG_FILE, LEGACY_WEIGHTS_FILE, WEIGHTS_FILE};
use hatn_core::learned::weights::WeightFile;
use hatn_core::learned::{HatnConfig, LearnedModel};

#[derive(Debug, clap::Args)]
pub struct ConvertModelArgs {
    /// Model directory holding `config.json` and `weights.bin`.
    pub dir: PathBuf,
    /// Keep `weights.bin` beside the new file (a hatn from before reads only it; this one reads
    /// `weights.safetensors` when it is there).
    #[arg(long)]
    pub keep_old: bool,
}

pub fn run(args: ConvertModelArgs) -> anyhow::Result<()> {
    let line = convert(&args.dir, args.keep_old)?;
    eprintln!("{line}");
    Ok(())
}

/// Converts `dir` and returns the line that says what was done.
pub fn convert(dir: &Path, keep_old: bool) -> anyhow::Result<String> {
    anyhow::ensure!(dir.is_dir(), "no model directory at {}", dir.display());
    let old_path = dir.join(LEGACY_WEIGHTS_FILE);
    let new_path = dir.join(WEIGHTS_FILE);
    if !old_path.exists() {
        anyhow::ensure!(
            new_path.exists(),
            "{} has neither {WEIGHTS_FILE} nor {LEGACY_WEIGHTS_FILE}",
            dir.display()
        );
        // Nothing to convert; still say whether what is there serves.
        LearnedModel::load(dir)?;
        return Ok(format!(
            "{}: already holds {WEIGHTS_FILE}; nothing to convert",
            dir.display()
        ));
    }
    let old = WeightFile::load_legacy(&old_path)?;
    // Refuse before writing anything if the old weights do not serve with this config.
    let config = HatnConfig::load(&dir.join(CONFIG_FILE))?;
    LearnedModel::from_weights(config, old.clone())
        .with_context(|| format!("{} does not match {CONFIG_FILE}", old_path.display()))?;
    if new_path.exists() {
        let existing = WeightFile::load(&new_path)?;
        anyhow::ensure!(
            existing.same_bits(&old),
            "{} and {} hold different weights; remove the one that is not this model's and run \
             again",
            new_path.display(),
            old_path.display()
        );
    } else {
        // Written beside and renamed, so a failure leaves no half file that loading would prefer.
        let tmp = dir.join(format!(".{WEIGHTS_FILE}.part"));
        let written = old.save(&tmp).and_then(|()| {
            let back = WeightFile::load(&tmp)?;
            anyhow::ensure!(
                back.same_bits(&old),
                "{} does not read back to the tensors of {}",
                tmp.display(),
                old_path.display()
            );
            std::fs::rename(&tmp, &new_path)
                .with_context(|| format!("renaming {} to {WEIGHTS_FILE}", tmp.display()))
        });
        if written.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        written?;
    }
    // The file as it now lies, read the way serving reads it.
    let (back, read) = WeightFile::load_dir(dir)?;
    anyhow::ensure!(
        read == new_path && back.same_bits(&old),
        "{} does not read back to the tensors of {}",
        new_path.display(),
        old_path.display()
    );
    let kept = if keep_old {
        format!("; {LEGACY_WEIGHTS_FILE} kept")
    } else {
        std::fs::remove_file(&old_path)
            .with_context(|| format!("removing {}", old_path.display()))?;
        format!("; {LEGACY_WEIGHTS_FILE} removed")
    };
    Ok(format!(
        "{}: wrote {WEIGHTS_FILE}, {} tensors, the same bits as {LEGACY_WEIGHTS_FILE}{kept}",
        dir.display(),
        old.tensors.len()
    ))
}
