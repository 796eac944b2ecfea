//! The floor a tick is measured against, taken in the same run as the ticks: the peak
//! multiply-add rate of one core, and the rate of the model's own dense products at their best
//! (64 rows, one per vehicle, operands in cache). A tick's FLOPs at peak is the time no
//! implementation of this model can beat on one core; the ratio to it is what a slow VM day
//! does not move.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::Serialize;

use hatn_core::learned::LearnedModel;
use hatn_core::numeric::floor::{peak_rates, product_rate};

/// How long the peak loops run (best of rounds of about a millisecond each).
const PEAK_BUDGET: Duration = Duration::from_millis(300);
/// How long each model shape runs.
const SHAPE_BUDGET: Duration = Duration::from_millis(60);
/// Rows of the model-shaped products: a 64-vehicle tick's vehicles, one row each.
const SHAPE_ROWS: usize = 64;

#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// The highest sustained multiply-add rate of one core, GFLOP/s (the best of the three
    /// below).
    pub peak_gflops: f64,
    pub peak_avx2_fma_gflops: Option<f64>,
    pub peak_avx512_fma_gflops: Option<f64>,
    pub peak_portable_gflops: f64,
    /// The kernels' dense product on the model's own shapes with 64 rows, GFLOP/s, at best:
    /// `edn_recurrent` (hidden to the three gates), `edn_dense`, `sgn_recurrent`.
    pub kernel_gflops: BTreeMap<String, f64>,
}

/// Measures the floor on the calling thread (the one that ran the one-thread ticks).
/// `model`: the model served, whose shapes are timed (none when path_cv is served).
pub fn measure(model: Option<&LearnedModel>) -> Floor {
    let peak = peak_rates(PEAK_BUDGET);
    let mut kernel_gflops = BTreeMap::new();
    if let Some(m) = model {
        let (edn, sgn) = (&m.config.edn, &m.config.sgn);
        for (name, d_in, d_out) in [
            ("edn_recurrent", edn.rnn_hidden, 3 * edn.rnn_hidden),
            ("edn_dense", edn.rnn_hidden, edn.dense),
            ("sgn_recurrent", sgn.rnn_hidden, 3 * sgn.rnn_hidden),
        ] {
            kernel_gflops.insert(
                name.to_owned(),
                product_rate(SHAPE_ROWS, d_in, d_out, SHAPE_BUDGET),
            );
        }
    }
    let peak_gflops = peak.best();
    Floor {
        peak_gflops,
        peak_avx2_fma_gflops: peak.avx2_fma,
        peak_avx512_fma_gflops: peak.avx512_fma,
        peak_portable_gflops: peak.portable,
        kernel_gflops,
    }
}

impl Floor {
    /// The time of `flops` at peak on one core, µs.
    pub fn at_peak_us(&self, flops: f64) -> f64 {
        flops / self.peak_gflops / 1e3
    }
}
