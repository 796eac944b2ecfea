//! Times one training step (SGN and EDN, default sizes, batch of the default config) on each
//! CPU backend, on samples of the recordings given:
//! `cargo run --release -p hatn-model --features ndarray --example step_timing -- MAP.osm TRACKS.csv`

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use burn::optim::AdamConfig;
use hatn_core::data::{ReadOptions, read_recordings};
use hatn_core::map::Map;
use hatn_core::scene::SceneConfig;
use hatn_model::model::CpuBackend;
use hatn_model::train::{edn_step, sgn_step};
use hatn_model::{Dataset, Hatn, HatnConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() == 3, "usage: step_timing MAP.osm TRACKS.csv");
    let map = Map::load(&PathBuf::from(&args[1])).context("loading the map")?;
    let recs = read_recordings(&[PathBuf::from(&args[2])], &ReadOptions::default())
        .context("reading the tracks")?;
    let (d, _) = Dataset::build(&map, &recs, 10, &SceneConfig::default(), |_| {});
    let cfg = HatnConfig::default();
    let b = cfg.train.batch;
    anyhow::ensure!(d.n >= b, "need at least {b} samples, got {}", d.n);
    let idx: Vec<usize> = (0..b).collect();
    let goal: Vec<f32> = idx.iter().map(|&i| d.ego_goal[i]).collect();
    for backend in [CpuBackend::Ndarray, CpuBackend::Flex] {
        let device = backend.device().autodiff();
        device.seed(1);
        let model = Hatn::new(cfg.clone(), device.clone());
        let (mut sgn, mut edn) = (model.sgn, model.edn);
        let mut o1 = AdamConfig::new().init();
        let mut o2 = AdamConfig::new().init();
        let (warm, steps) = (3, 20);
        let mut t_sgn = 0.0;
        let mut t_edn = 0.0;
        for i in 0..warm + steps {
            let t = Instant::now();
            sgn = sgn_step(sgn, &mut o1, &d, &idx, &cfg, &device).0;
            let a = t.elapsed().as_secs_f64();
            let t = Instant::now();
            edn = edn_step(edn, &mut o2, &d, &idx, goal.clone(), 1e-3, 0.0, &device).0;
            let e = t.elapsed().as_secs_f64();
            if i >= warm {
                t_sgn += a;
                t_edn += e;
            }
        }
        println!(
            "{}: SGN step {:.1} ms, EDN step {:.1} ms (batch {b}, mean of {steps})",
            backend.name(),
            1e3 * t_sgn / steps as f64,
            1e3 * t_edn / steps as f64
        );
    }
    Ok(())
}
