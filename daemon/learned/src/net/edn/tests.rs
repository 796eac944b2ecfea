use super::*;

/// Relative positions (running sums of the increments) of the first `tau` steps.
fn positions(inc: &Increments, tau: usize) -> Vec<f32> {
    let (mut s, mut d) = (0.0, 0.0);
    let mut out = Vec::new();
    for k in 0..tau {
        s += inc[2 * k];
        d += inc[2 * k + 1];
        out.extend([s, d]);
    }
    out
}

/// The work counters `hatn bench` turns into FLOPs count what was run.
#[test]
fn passes_count_their_work() {
    let (edn, history) = random_edn(8, 6, 4);
    let theta = edn.output_parameters();
    let mut s = Scratch::default();
    let mut inc = [0.0; 2 * T_F];
    edn.encode(&history, &mut s);
    edn.decode(&history, 10.0, &mut s, &mut inc);
    assert_eq!(s.work.edn_encodes, 1);
    assert_eq!(s.work.edn_decode_steps, T_F as u64);
    assert_eq!(s.work.jacobian_steps, 0);
    // Three differentiated steps carry 0, 2 and 4 tangents.
    edn.first_steps_from_context([0.5, 0.0], 10.0, &theta, 3, &mut s, &mut inc);
    assert_eq!(s.work.edn_decode_steps, T_F as u64 + 3);
    assert_eq!(s.work.jacobian_steps, 3);
    assert_eq!(s.work.tangent_steps, 6);
    let before = s.work;
    edn.encode(&history, &mut s);
    let step = s.work.since(&before);
    assert_eq!((step.edn_encodes, step.edn_decode_steps), (1, 0));
    // One decoding step: the GRU's two fused products, two dense layers and the output.
    let (h, d) = (8u64, 6u64);
    let expected = 2 * 3 * h * (DECODER_IN as u64 + h) + 2 * h * d + 2 * d * d + 2 * d * 2;
    assert_eq!(edn.decode_step_flops(), expected);
}

/// Rows decoded together give, bit for bit, what each gives alone (the products sum in the
/// same order), each with its own goal, start and output layer; row 0's Jacobian too.
#[test]
fn rows_decoded_together_match_rows_decoded_alone() {
    for skip in [false, true] {
        rows_together_match_alone(random_edn_with(8, 6, 5, skip));
    }
    rows_together_match_alone(random_edn_gained(8, 6, 5));
    rows_together_match_alone(random_edn_linear(8, 6, 5, 0.4));
}

fn rows_together_match_alone((edn, base): (Edn, Vec<f32>)) {
    let rows = 7;
    let histories: Vec<Vec<f32>> = (0..rows)
        .map(|r| {
            base.iter()
                .enumerate()
                .map(|(i, v)| v + 0.05 * ((r * 31 + i) as f32).sin())
                .collect()
        })
        .collect();
    let theta = edn.output_parameters();
    let adapted: Vec<f32> = theta
        .iter()
        .enumerate()
        .map(|(i, t)| t + 0.2 * (i as f32).cos())
        .collect();
    let layer = |r: usize| match r % 3 {
        0 => Some(&adapted[..]),
        1 => None,
        _ => Some(&theta[..]),
    };
    let goal = |r: usize| 8.0 + r as f32;
    let mut s = Scratch::default();
    let mut alone = vec![[0.0f32; 2 * T_F]; rows];
    let mut jacobian = Vec::new();
    for r in 0..rows {
        edn.encode(&histories[r], &mut s);
        if r == 0 {
            edn.decode_with_jacobian(
                &histories[r],
                goal(r),
                layer(r),
                4,
                3,
                &mut s,
                &mut alone[r],
            );
            jacobian = s.jacobian.clone();
        } else {
            edn.decode_adapted(&histories[r], goal(r), layer(r), 4, &mut s, &mut alone[r]);
        }
    }
    let stacked: Vec<f32> = histories.concat();
    edn.encode_rows(&stacked, rows, &mut s);
    let specs: Vec<DecodeRow<'_>> = (0..rows)
        .map(|r| DecodeRow::of(&histories[r], goal(r), layer(r)))
        .collect();
    let mut together = vec![[0.0f32; 2 * T_F]; rows];
    edn.decode_rows(&specs, 4, 3, T_F, &mut s, &mut together);
    assert_eq!(together, alone);
    assert_eq!(s.jacobian, jacobian);
    assert_eq!(s.work.edn_decode_steps, (2 * rows * T_F) as u64);
}

#[test]
fn the_first_steps_jacobian_matches_finite_differences() {
    for skip in [false, true] {
        jacobian_matches_finite_differences(random_edn_with(8, 6, 3, skip));
    }
    jacobian_matches_finite_differences(random_edn_gained(8, 6, 3));
    jacobian_matches_finite_differences(random_edn_linear(8, 6, 3, 0.4));
}

/// The linear fallback moves every served increment toward the current one plus its
/// linear map of the history by the blend; at 0 it leaves the EDN's bit for bit.
#[test]
fn the_linear_fallback_blends_every_increment_toward_its_own() {
    let (gained, history) = random_edn_gained(8, 6, 7);
    let start = DecodeRow::of(&history, 10.0, None).prev;
    let mut s = Scratch::default();
    let mut plain = [0.0; 2 * T_F];
    gained.encode(&history, &mut s);
    gained.decode(&history, 10.0, &mut s, &mut plain);
    for blend in [0.0f32, 0.3, 1.0] {
        let (edn, _) = random_edn_linear(8, 6, 7, blend);
        let mut lin = [0.0f32; 2 * T_F];
        let (layer, _) = edn.linear.as_ref().expect("a fallback");
        layer.forward(&history, 1, &mut lin);
        let mut out = [0.0; 2 * T_F];
        edn.encode(&history, &mut s);
        edn.decode(&history, 10.0, &mut s, &mut out);
        if blend == 0.0 {
            assert_eq!(out, plain);
            continue;
        }
        for i in 0..2 * T_F {
            let want = plain[i] + blend * (start[i % 2] + lin[i] - plain[i]);
            assert!(
                (out[i] - want).abs() < 1e-5,
                "{i}: {} against {want}",
                out[i]
            );
        }
    }
}

/// The skip path adds to every increment what the history alone fixes.
#[test]
fn the_skip_path_adds_a_linear_map_of_the_history() {
    let (plain, history) = random_edn_with(8, 6, 7, false);
    let (with, _) = random_edn_with(8, 6, 7, true);
    let skip = with.skip.clone().expect("a skip path");
    let mut linear = [0.0f32; 2 * T_F];
    skip.forward(&history, 1, &mut linear);
    let mut s = Scratch::default();
    let (mut a, mut b) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
    plain.encode(&history, &mut s);
    plain.decode(&history, 10.0, &mut s, &mut a);
    with.encode(&history, &mut s);
    assert_eq!(s.context().len(), 8 + 2 * T_F);
    with.decode(&history, 10.0, &mut s, &mut b);
    // The same weights otherwise (the skip's are drawn last): the first step differs by
    // the skip's first increment exactly as far as the decoder is concerned.
    assert!((b[0] - a[0] - linear[0]).abs() < 1e-5 && (b[1] - a[1] - linear[1]).abs() < 1e-5);
    assert!(a.iter().zip(&b).any(|(x, y)| x != y));
}

/// The gains keep a share of the decoder's change of each increment: the first step (whose
/// input does not depend on them) is the start plus the gain times the ungained change.
#[test]
fn the_gains_scale_the_decoders_change_of_each_increment() {
    let (plain, history) = random_edn_with(8, 6, 7, true);
    let (gained, _) = random_edn_gained(8, 6, 7);
    let g = gained.gain.clone().expect("gains");
    let mut skip = [0.0f32; 2 * T_F];
    plain
        .skip
        .as_ref()
        .expect("a skip path")
        .forward(&history, 1, &mut skip);
    let start = DecodeRow::of(&history, 10.0, None).prev;
    let mut s = Scratch::default();
    let (mut a, mut b) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
    plain.encode(&history, &mut s);
    plain.decode(&history, 10.0, &mut s, &mut a);
    gained.encode(&history, &mut s);
    gained.decode(&history, 10.0, &mut s, &mut b);
    for c in 0..2 {
        let change = a[c] - skip[c] - start[c];
        let want = start[c] + g[c] * change + skip[c];
        assert!(
            (b[c] - want).abs() < 1e-5,
            "coordinate {c}: {} against {want}",
            b[c]
        );
    }
    assert!(a.iter().zip(&b).all(|(x, y)| x != y));
}

fn jacobian_matches_finite_differences((edn, history): (Edn, Vec<f32>)) {
    let mut theta = edn.output_parameters();
    // Away from the trained point, so the feedback through the decoder is exercised.
    theta
        .iter_mut()
        .enumerate()
        .for_each(|(i, t)| *t += 0.3 * (i as f32).sin());
    let n = theta.len();
    let mut s = Scratch::default();
    let mut inc = [0.0; 2 * T_F];
    for tau in [1, 2, 4, 9] {
        edn.encode(&history, &mut s);
        edn.decode_with_jacobian(&history, 12.0, Some(&theta), T_F, tau, &mut s, &mut inc);
        let jac = s.jacobian.clone();
        assert_eq!(jac.len(), 2 * tau * n);
        let mut worst = 0.0f32;
        for i in 0..n {
            let eps = 1e-2;
            let mut plus = theta.clone();
            plus[i] += eps;
            let mut minus = theta.clone();
            minus[i] -= eps;
            edn.decode_adapted(&history, 12.0, Some(&plus), T_F, &mut s, &mut inc);
            let p = positions(&inc, tau);
            edn.decode_adapted(&history, 12.0, Some(&minus), T_F, &mut s, &mut inc);
            let m = positions(&inc, tau);
            for r in 0..2 * tau {
                let numeric = (p[r] - m[r]) / (2.0 * eps);
                worst = worst.max((numeric - jac[r * n + i]).abs());
            }
        }
        assert!(worst < 1e-3, "tau {tau}: worst Jacobian error {worst}");
    }
    // The increments are those of the plain decode.
    let mut plain = [0.0; 2 * T_F];
    edn.decode_adapted(&history, 12.0, Some(&theta), T_F, &mut s, &mut plain);
    edn.decode_with_jacobian(&history, 12.0, Some(&theta), T_F, 3, &mut s, &mut inc);
    assert_eq!(plain, inc);
}
