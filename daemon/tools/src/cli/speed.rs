//! `hatn eval --speed`: time per batch of vehicles of the model's forward pass in burn, of the
//! plain-f32 path hatnd serves, and of that path with online adaptation (the Jacobian of the
//! first τ steps and the MEKF correction), for 8, 32, 64 and 128 vehicles, in one run.
//!
//! The vehicles are real samples of the recordings (their windows, cycled when there are
//! fewer); scene and graph building are not timed here (see the engine benches). Each figure is
//! the median of several repetitions on this thread.

use std::time::Instant;

use anyhow::Context as _;
use serde::Serialize;

use hatn_core::data::Recording;
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::{MekfConfig, VehicleAdaptation};
use hatn_core::learned::features::{EDN_IN, SGN_IN, SgnInput};
use hatn_core::learned::net::{DecodeRow, Increments, Scratch, SgnOutput};
use hatn_core::map::Map;
use hatn_core::scene::{MAX_NODES, SceneConfig};
use hatn_model::burn::prelude::{Tensor, TensorData};
use hatn_model::dataset::Dataset;
use hatn_model::model::{CpuBackend, Hatn, edn_history};
use hatn_types::{T_F, T_H};

pub const BATCHES: [usize; 4] = [8, 32, 64, 128];
const REPETITIONS: usize = 9;

/// Microseconds per batch, keyed by batch size.
pub type PerBatch = std::collections::BTreeMap<String, f64>;

#[derive(Debug, Clone, Serialize)]
pub struct SpeedReport {
    pub burn_forward_us: PerBatch,
    /// The fast path batched over the vehicles: an SGN pass per graph, then one EDN encoding and
    /// one decoding of all the vehicles' rows ([`Edn::encode_rows`], [`Edn::decode_rows`]).
    pub fast_forward_us: PerBatch,
    /// The same with online adaptation: every row decoded with its vehicle's adapted layer, then
    /// each vehicle's correction (the τ steps re-predicted with their Jacobian, the filter update).
    pub fast_adapt_us: PerBatch,
    /// `burn_forward_us / fast_forward_us` at each batch size.
    pub fast_speedup: PerBatch,
    /// The fast path called one vehicle at a time, with and without adaptation.
    pub fast_per_vehicle_us: PerBatch,
    pub fast_adapt_per_vehicle_us: PerBatch,
    /// The EDN alone (encoder and decoder toward the true goal): burn, the fast path batched,
    /// and one vehicle at a time.
    pub burn_edn_us: PerBatch,
    pub fast_edn_us: PerBatch,
    pub fast_edn_per_vehicle_us: PerBatch,
    pub samples: usize,
    pub backend: &'static str,
    pub mekf: MekfConfig,
}

fn median_us(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..REPETITIONS)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[REPETITIONS / 2]
}

pub fn speed(
    map: &Map,
    recordings: &[Recording],
    model_dir: &std::path::Path,
    mekf: MekfConfig,
) -> anyhow::Result<SpeedReport> {
    let backend = CpuBackend::default();
    let burn = Hatn::load(model_dir, backend.device())
        .with_context(|| format!("loading the burn model {}", model_dir.display()))?;
    let fast = LearnedModel::load(model_dir)
        .with_context(|| format!("loading --model {}", model_dir.display()))?;
    let (d, _) = Dataset::build(map, recordings, 10, &SceneConfig::default(), |_| {});
    anyhow::ensure!(
        d.n > 0,
        "the recordings have no sample to time the model on"
    );
    let per = MAX_NODES * T_H * SGN_IN;
    let edn_row = T_H * EDN_IN;
    let inputs: Vec<(SgnInput, &[f32])> = (0..d.n.min(128))
        .map(|i| {
            let sgn = SgnInput {
                abs: d.abs[i * per..(i + 1) * per].to_vec(),
                rel: d.rel[i * per..(i + 1) * per].to_vec(),
                node: d.node[i * MAX_NODES..(i + 1) * MAX_NODES].to_vec(),
                candidate: d.candidate[i * MAX_NODES..(i + 1) * MAX_NODES].to_vec(),
            };
            (sgn, &d.edn[i * edn_row..(i + 1) * edn_row])
        })
        .collect();
    let base = fast.edn.output_parameters();
    let mut states: Vec<VehicleAdaptation> = (0..128)
        .map(|_| VehicleAdaptation::new(&base, mekf))
        .collect();
    let mut s = Scratch::default();
    let mut intention = SgnOutput::default();
    let mut inc: Increments = [0.0; 2 * T_F];
    let error = vec![1e-3f32; 2 * mekf.tau];
    let mut report = SpeedReport {
        burn_forward_us: PerBatch::new(),
        fast_forward_us: PerBatch::new(),
        fast_adapt_us: PerBatch::new(),
        fast_speedup: PerBatch::new(),
        fast_per_vehicle_us: PerBatch::new(),
        fast_adapt_per_vehicle_us: PerBatch::new(),
        burn_edn_us: PerBatch::new(),
        fast_edn_us: PerBatch::new(),
        fast_edn_per_vehicle_us: PerBatch::new(),
        samples: d.n,
        backend: backend.name(),
        mekf,
    };
    for n in BATCHES {
        let idx: Vec<usize> = (0..n).map(|i| i % d.n).collect();
        let mut failed = None;
        let burn_us = median_us(|| {
            if let Err(e) = burn.predict(&d, &idx, n) {
                failed = Some(e);
            }
        });
        if let Some(e) = failed {
            return Err(e.context("the burn forward pass"));
        }
        let goals: Vec<f32> = idx.iter().map(|&i| d.ego_goal[i]).collect();
        let burn_edn = median_us(|| {
            let history = edn_history(&d, &idx, &burn.device);
            let goal = Tensor::<1>::from_data(TensorData::new(goals.clone(), [n]), &burn.device);
            // Reading the result back is part of serving it.
            let _ = burn.edn.forward(history, goal).into_data();
        });
        // The batch's EDN inputs one after another, as `encode_rows` takes them.
        let mut histories = Vec::with_capacity(n * edn_row);
        for &i in &idx {
            histories.extend_from_slice(inputs[i % inputs.len()].1);
        }
        let history = |v: usize| &histories[v * edn_row..(v + 1) * edn_row];
        let mut incs: Vec<Increments> = vec![[0.0; 2 * T_F]; n];
        let mut goal_of = vec![0.0f32; n];
        let fast_edn = median_us(|| {
            fast.edn.encode_rows(&histories, n, &mut s);
            let rows: Vec<DecodeRow<'_>> = (0..n)
                .map(|v| DecodeRow::of(history(v), goals[v], None))
                .collect();
            fast.edn.decode_rows(&rows, 0, 0, T_F, &mut s, &mut incs);
        });
        let fast_us = median_us(|| {
            sgn_goals(&fast, &inputs, &idx, &mut s, &mut goal_of);
            fast.edn.encode_rows(&histories, n, &mut s);
            let rows: Vec<DecodeRow<'_>> = (0..n)
                .map(|v| DecodeRow::of(history(v), goal_of[v], None))
                .collect();
            fast.edn.decode_rows(&rows, 0, 0, T_F, &mut s, &mut incs);
        });
        let width = fast.edn.context_width();
        let mut contexts = vec![0.0f32; n * width];
        let adapt_us = median_us(|| {
            sgn_goals(&fast, &inputs, &idx, &mut s, &mut goal_of);
            fast.edn.encode_rows(&histories, n, &mut s);
            contexts.copy_from_slice(&s.contexts()[..n * width]);
            let horizon = states[0].horizon();
            let rows: Vec<DecodeRow<'_>> = (0..n)
                .map(|v| DecodeRow::of(history(v), goal_of[v], Some(states[v].theta())))
                .collect();
            fast.edn
                .decode_rows(&rows, horizon, 0, T_F, &mut s, &mut incs);
            drop(rows);
            // Each vehicle's correction: its τ steps re-predicted from the context with the
            // Jacobian (what `observe` runs once τ frames are in), then the filter update.
            for (v, state) in states[..n].iter_mut().enumerate() {
                s.set_context(&contexts[v * width..(v + 1) * width]);
                let row = DecodeRow::of(history(v), goal_of[v], None);
                let tau = state.tau();
                fast.edn.first_steps_from_context(
                    row.prev,
                    row.goal_m,
                    state.theta(),
                    tau,
                    &mut s,
                    &mut incs[v],
                );
                state.filter.update(&s.jacobian, &error);
            }
        });
        let fast_edn_per_vehicle = median_us(|| {
            for (&i, &g) in idx.iter().zip(&goals) {
                let (_, edn) = &inputs[i % inputs.len()];
                fast.edn.encode(edn, &mut s);
                fast.edn.decode(edn, g, &mut s, &mut inc);
            }
        });
        let fast_per_vehicle = median_us(|| {
            for &i in &idx {
                let (sgn, edn) = &inputs[i % inputs.len()];
                fast.sgn.forward(sgn, &mut s, &mut intention);
                fast.edn.encode(edn, &mut s);
                fast.edn
                    .decode(edn, intention.goal_mean_m(), &mut s, &mut inc);
            }
        });
        let adapt_per_vehicle = median_us(|| {
            for (v, &i) in idx.iter().enumerate() {
                let (sgn, edn) = &inputs[i % inputs.len()];
                let state = &mut states[v];
                fast.sgn.forward(sgn, &mut s, &mut intention);
                fast.edn.encode(edn, &mut s);
                let (horizon, tau) = (state.horizon(), state.tau());
                let goal = intention.goal_mean_m();
                let theta = state.theta();
                if state.relinearizes() {
                    // The prediction, then the correction's re-prediction of τ steps with
                    // their Jacobian (what `observe` runs once τ frames are in).
                    fast.edn
                        .decode_adapted(edn, goal, Some(theta), horizon, &mut s, &mut inc);
                    let prev = DecodeRow::of(edn, goal, None).prev;
                    fast.edn
                        .first_steps_from_context(prev, goal, theta, tau, &mut s, &mut inc);
                } else {
                    fast.edn.decode_with_jacobian(
                        edn,
                        goal,
                        Some(theta),
                        horizon,
                        tau,
                        &mut s,
                        &mut inc,
                    );
                }
                state.filter.update(&s.jacobian, &error);
            }
        });
        let key = n.to_string();
        report.burn_forward_us.insert(key.clone(), burn_us);
        report.fast_forward_us.insert(key.clone(), fast_us);
        report.fast_adapt_us.insert(key.clone(), adapt_us);
        report.fast_speedup.insert(key.clone(), burn_us / fast_us);
        report
            .fast_per_vehicle_us
            .insert(key.clone(), fast_per_vehicle);
        report
            .fast_adapt_per_vehicle_us
            .insert(key.clone(), adapt_per_vehicle);
        report.burn_edn_us.insert(key.clone(), burn_edn);
        report.fast_edn_us.insert(key.clone(), fast_edn);
        report
            .fast_edn_per_vehicle_us
            .insert(key, fast_edn_per_vehicle);
    }
    Ok(report)
}

/// The SGN of each vehicle of the batch, one graph at a time, and its expected goal.
fn sgn_goals(
    fast: &LearnedModel,
    inputs: &[(SgnInput, &[f32])],
    idx: &[usize],
    s: &mut Scratch,
    goal_of: &mut [f32],
) {
    let mut intention = SgnOutput::default();
    for (goal, &i) in goal_of.iter_mut().zip(idx) {
        fast.sgn
            .forward(&inputs[i % inputs.len()].0, s, &mut intention);
        *goal = intention.goal_mean_m();
    }
}

pub fn table(r: &SpeedReport) -> String {
    let mut out = format!(
        "model time per batch (us; {} samples, burn on {}, MEKF tau {}; fast path batched over \
         the vehicles, and one vehicle at a time)\n  {:>8} {:>13} {:>13} {:>13} {:>9} {:>13} {:>13} {:>9} {:>9} {:>9}\n",
        r.samples,
        r.backend,
        r.mekf.tau,
        "vehicles",
        "burn forward",
        "fast forward",
        "fast + MEKF",
        "speed-up",
        "per vehicle",
        "+ MEKF",
        "burn EDN",
        "fast EDN",
        "per veh."
    );
    for n in BATCHES {
        let k = n.to_string();
        out += &format!(
            "  {:>8} {:>13.0} {:>13.0} {:>13.0} {:>8.1}x {:>13.0} {:>13.0} {:>9.0} {:>9.0} {:>9.0}\n",
            n,
            r.burn_forward_us[&k],
            r.fast_forward_us[&k],
            r.fast_adapt_us[&k],
            r.fast_speedup[&k],
            r.fast_per_vehicle_us[&k],
            r.fast_adapt_per_vehicle_us[&k],
            r.burn_edn_us[&k],
            r.fast_edn_us[&k],
            r.fast_edn_per_vehicle_us[&k]
        );
    }
    out
}
