//! Randomly initialised EDNs for the tests of the decoder and of online adaptation.

use super::*;

/// A randomly initialised EDN and an input history, for tests of the decoder's derivatives.
pub(crate) fn random_edn(hidden: usize, dense: usize, seed: u64) -> (Edn, Vec<f32>) {
    random_edn_with(hidden, dense, seed, false)
}

/// [`random_edn`], with a random skip path when `skip`.
pub(crate) fn random_edn_with(
    hidden: usize,
    dense: usize,
    seed: u64,
    skip: bool,
) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, skip, false, None)
}

/// [`random_edn_with`] with a skip path and gains (0.3 to 1.1) on the decoder's changes.
pub(crate) fn random_edn_gained(hidden: usize, dense: usize, seed: u64) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, true, true, None)
}

/// [`random_edn_gained`] with a linear fallback of weight `blend`.
pub(crate) fn random_edn_linear(
    hidden: usize,
    dense: usize,
    seed: u64,
    blend: f32,
) -> (Edn, Vec<f32>) {
    random_edn_full(hidden, dense, seed, true, true, Some(blend))
}

fn random_edn_full(
    hidden: usize,
    dense: usize,
    seed: u64,
    skip: bool,
    gain: bool,
    linear: Option<f32>,
) -> (Edn, Vec<f32>) {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.8
    };
    let mut w = WeightFile::default();
    let mut add = |w: &mut WeightFile, name: String, shape: Vec<usize>| {
        let len = shape.iter().product();
        w.insert(name, shape, (0..len).map(|_| next()).collect());
    };
    for (net, d_in) in [("encoder", EDN_IN), ("decoder", DECODER_IN)] {
        for gate in GATES {
            let p = format!("edn.{net}.{gate}");
            add(&mut w, format!("{p}.input.weight"), vec![d_in, hidden]);
            add(&mut w, format!("{p}.input.bias"), vec![hidden]);
            add(&mut w, format!("{p}.hidden.weight"), vec![hidden, hidden]);
            add(&mut w, format!("{p}.hidden.bias"), vec![hidden]);
        }
    }
    for (name, d_in, d_out) in [
        ("dense1", hidden, dense),
        ("dense2", dense, dense),
        ("output", dense, 2),
    ] {
        add(&mut w, format!("edn.{name}.weight"), vec![d_in, d_out]);
        add(&mut w, format!("edn.{name}.bias"), vec![d_out]);
    }
    if skip {
        add(
            &mut w,
            "edn.skip.weight".into(),
            vec![T_H * EDN_IN, 2 * T_F],
        );
        add(&mut w, "edn.skip.bias".into(), vec![2 * T_F]);
    }
    if gain {
        let g: Vec<f32> = (0..2 * T_F).map(|_| 0.7 + next()).collect();
        w.insert("edn.gain", vec![2 * T_F], g);
    }
    if linear.is_some() {
        let n = T_H * EDN_IN * 2 * T_F;
        let weight: Vec<f32> = (0..n).map(|_| 0.1 * next()).collect();
        let bias: Vec<f32> = (0..2 * T_F).map(|_| next()).collect();
        w.insert("edn.linear.weight", vec![T_H * EDN_IN, 2 * T_F], weight);
        w.insert("edn.linear.bias", vec![2 * T_F], bias);
    }
    let edn = Edn::load(
        &mut w,
        hidden,
        dense,
        crate::config::IntentionSignal::GoalTime,
        skip,
        gain,
        linear,
    )
    .expect("a complete random EDN");
    // A vehicle at about 8 m/s: increments of 0.8 m along the path, small lateral ones.
    let history = (0..T_H * EDN_IN)
        .map(|i| match i % EDN_IN {
            0 => 0.8,
            1 => 0.01 * (i as f32).sin(),
            _ => 0.3 * (i as f32 * 0.7).cos(),
        })
        .collect();
    (edn, history)
}
