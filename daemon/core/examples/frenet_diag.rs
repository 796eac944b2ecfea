//! Where does ridge_path lose against ridge? A diagnostic of the reference-path geometry on
//! real recordings (issue 9): per-path errors, error by step, the error along and across the
//! direction of travel, a ridge along each track's own driven line (the oracle path), the
//! Frenet round trip along the tracks, the jitter that the path geometry adds to (s, d) along
//! smooth tracks, and the worst samples.
//!
//! cargo run --release -p hatn-core --example frenet_diag -- MAP.osm FIT_DIR_OR_FILES... -- EVAL...
//!
//! `WIDTHS=1` (environment) prints every road lanelet's width. (The lanes of two-lane
//! lanelets, once an experiment here, are now paths of the map: `map::paths`.)

// A diagnostic that walks several parallel arrays by index.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use glam::DVec2;
use hatn_core::baselines::{RidgePath, RidgePlain};
use hatn_core::data::{ReadOptions, read_recordings, windows};
use hatn_core::eval::{assign_recording, fit_ridge, future};
use hatn_core::frenet::Frenet;
use hatn_core::map::Map;
use hatn_core::scene::TrackPath;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sep = args
        .iter()
        .position(|a| a == "--")
        .ok_or_else(|| anyhow::anyhow!("usage: MAP FIT... -- EVAL... [-- EVAL_MAP]"))?;
    let map = Map::load(&PathBuf::from(&args[0]))?;
    let fit: Vec<PathBuf> = args[1..sep].iter().map(PathBuf::from).collect();
    let rest = &args[sep + 1..];
    let (eval, eval_map) = match rest.iter().position(|a| a == "--") {
        Some(i) => (&rest[..i], Some(Map::load(&PathBuf::from(&rest[i + 1]))?)),
        None => (rest, None),
    };
    let eval: Vec<PathBuf> = eval.iter().map(PathBuf::from).collect();
    let opts = ReadOptions::default();
    let fit_recs = read_recordings(&fit, &opts)?;
    let emap = eval_map.as_ref().unwrap_or(&map);
    let models = fit_ridge(&map, &fit_recs, 1)?;
    let oracle = fit_oracle(&fit_recs)?;
    let ridge_path = models.ridge_path();
    let recs = read_recordings(&eval, &opts)?;

    let mut max_k = 0.0f64;
    let mut max_k_path = 0;
    for p in &emap.reference_paths {
        let pts = p.line.arc_lengths();
        for &s in pts {
            let k = p.line.curvature_at(s).abs();
            if k > max_k {
                max_k = k;
                max_k_path = p.id;
            }
        }
    }
    if let Ok(ids) = std::env::var("DUMP_PATHS") {
        for id in ids.split(',').filter_map(|x| x.parse::<u32>().ok()) {
            let p = emap.path(id);
            print!(
                "path {id} len {:.1} offset {:.2} k:",
                p.length(),
                p.max_offset_from_centreline_m
            );
            let mut s = 0.0;
            while s < p.length() {
                print!(" {:.0}:{:.3}", s, p.line.curvature_at(s));
                s += 2.0;
            }
            println!();
        }
    }
    let max_off = emap
        .reference_paths
        .iter()
        .map(|p| p.max_offset_from_centreline_m)
        .fold(0.0, f64::max);
    let mut offs: Vec<(f64, u32)> = emap
        .reference_paths
        .iter()
        .map(|p| (p.max_offset_from_centreline_m, p.id))
        .collect();
    offs.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!(
        "offsets: {:?}",
        offs.iter()
            .map(|(o, i)| format!("{i}:{o:.2}"))
            .collect::<Vec<_>>()
    );
    if std::env::var("WIDTHS").is_ok() {
        let mut widths: Vec<(f64, i64)> = emap
            .lanelets
            .iter()
            .filter(|l| l.subtype == "road" || l.subtype.is_empty())
            .map(|l| (lanelet_width(l), l.osm_id))
            .collect();
        widths.sort_by(|a, b| b.0.total_cmp(&a.0));
        println!(
            "lanelet widths at their middle (m), widest first: {:?}",
            widths
                .iter()
                .map(|(w, id)| format!("{id}:{w:.1}"))
                .collect::<Vec<_>>()
        );
    }
    println!(
        "paths {} max |curvature| {max_k:.3} 1/m on path {max_k_path}; max offset from raw centreline {max_off:.2} m",
        emap.reference_paths.len()
    );

    // Per path: (n, sum ridge ADE, sum ridge_path ADE).
    let mut per_path: BTreeMap<u32, (usize, f64, f64)> = BTreeMap::new();
    let mut by_step_plain = [0.0f64; 30];
    let mut by_step_path = [0.0f64; 30];
    let mut n = 0usize;
    let mut worst: Vec<(f64, String)> = Vec::new();
    let mut rt_max = 0.0f64;
    let mut rt_n = 0usize;
    let mut rt_bad: Vec<(f64, String)> = Vec::new();
    let mut recon_max = 0.0f64;
    // Jitter: RMS of the second difference of (s, d) minus that of the Cartesian track.
    let (mut j_cart, mut j_fren, mut j_n) = (0.0f64, 0.0f64, 0usize);
    let mut d_abs_max = 0.0f64;
    let mut cv1 = [(0usize, 0.0f64, 0.0f64); 5];
    // Error along and across the true future's direction of travel: [plain, path] x [along, across].
    let mut split_ade = [[0.0f64; 2]; 2];
    let mut split_fde = [[0.0f64; 2]; 2];
    let (mut oracle_ade, mut oracle_fde) = (0.0f64, 0.0f64);
    // By |d| now (<0.5, <1, <2, >=2 m): samples, sum ridge ADE, sum ridge_path ADE.
    let mut by_d = [(0usize, 0.0f64, 0.0f64); 4];
    for rec in &recs {
        let assigned = assign_recording(emap, rec);
        let arcs: Vec<Vec<f64>> = rec.tracks.iter().map(own_arc).collect();
        for (ti, a) in assigned.iter().enumerate() {
            let Some((pid, fr)) = a else { continue };
            let line = &emap.path(*pid).line;
            let t = &rec.tracks[ti];
            for (p, f) in t.points.iter().zip(fr) {
                if f.d.abs() <= 5.0 {
                    let e = line.to_cartesian(*f).distance(p.pos);
                    rt_max = rt_max.max(e);
                    rt_n += 1;
                    if e > 0.01 {
                        rt_bad.push((
                            e,
                            format!(
                                "{} track {} frame {} path {pid} s {:.2}/{:.1} d {:.2} k {:.3}",
                                rec.name,
                                t.id,
                                p.frame,
                                f.s,
                                line.length(),
                                f.d,
                                line.curvature_at(f.s)
                            ),
                        ));
                    }
                }
                d_abs_max = d_abs_max.max(f.d.abs());
            }
            for i in 1..t.points.len().saturating_sub(1) {
                let fc = Frenet {
                    s: 2.0 * fr[i].s - fr[i - 1].s,
                    d: 2.0 * fr[i].d - fr[i - 1].d,
                };
                let e_f = line.to_cartesian(fc).distance(t.points[i + 1].pos);
                let e_c =
                    (2.0 * t.points[i].pos - t.points[i - 1].pos).distance(t.points[i + 1].pos);
                let kd = (line.curvature_at(fr[i].s) * fr[i].d).abs();
                let b = if fr[i].d.abs() > 5.0 {
                    4
                } else if kd > 0.3 {
                    3
                } else if kd > 0.1 {
                    2
                } else if kd > 0.02 {
                    1
                } else {
                    0
                };
                cv1[b].0 += 1;
                cv1[b].1 += e_c;
                cv1[b].2 += e_f;
                let c = t.points[i + 1].pos - 2.0 * t.points[i].pos + t.points[i - 1].pos;
                let ds = fr[i + 1].s - 2.0 * fr[i].s + fr[i - 1].s;
                let dd = fr[i + 1].d - 2.0 * fr[i].d + fr[i - 1].d;
                j_cart += c.length_squared();
                j_fren += ds * ds + dd * dd;
                j_n += 1;
            }
        }
        let routes: Vec<Option<TrackPath>> = assigned
            .iter()
            .map(|a| {
                a.as_ref().map(|(path, frenet)| TrackPath {
                    path: *path,
                    frenet: frenet.clone().into(),
                })
            })
            .collect();
        for w in windows(rec, 10) {
            let Some(route) = &routes[w.track] else {
                continue;
            };
            let track = &rec.tracks[w.track];
            let Some(truth) = future(track, w) else {
                continue;
            };
            let Some(pp) = RidgePlain::predict(&models.plain.model, track, w.current) else {
                continue;
            };
            let Some(pf) = RidgePath::predict(ridge_path, emap, track, route, w.current) else {
                continue;
            };
            // The true future through the Frenet frame: what a perfect ridge_path would give.
            let line = &emap.path(route.path).line;
            let mut f: Frenet = route.frenet[w.current];
            for k in 0..30 {
                let g = route.frenet[w.current + k + 1];
                f.s += g.s - route.frenet[w.current + k].s;
                f.d += g.d - route.frenet[w.current + k].d;
                recon_max = recon_max.max(line.to_cartesian(f).distance(truth[k]));
            }
            let mut a = 0.0;
            let mut b = 0.0;
            for k in 0..30 {
                let prev = if k == 0 {
                    track.points[w.current].pos
                } else {
                    truth[k - 1]
                };
                let next = if k == 29 { truth[k] } else { truth[k + 1] };
                let dir = (next - prev).normalize_or_zero();
                if dir != DVec2::ZERO {
                    for (m, pred) in [&pp, &pf].into_iter().enumerate() {
                        let e = pred[k] - truth[k];
                        let (al, ac) = (e.dot(dir).abs(), e.perp_dot(dir).abs());
                        split_ade[m][0] += al / 30.0;
                        split_ade[m][1] += ac / 30.0;
                        if k == 29 {
                            split_fde[m][0] += al;
                            split_fde[m][1] += ac;
                        }
                    }
                }
                let ea = pp[k].distance(truth[k]);
                let eb = pf[k].distance(truth[k]);
                by_step_plain[k] += ea;
                by_step_path[k] += eb;
                a += ea / 30.0;
                b += eb / 30.0;
            }
            if let Some(po) = predict_oracle(&oracle, track, &arcs[w.track], w.current) {
                oracle_ade += (0..30).map(|k| po[k].distance(truth[k])).sum::<f64>() / 30.0;
                oracle_fde += po[29].distance(truth[29]);
            }
            n += 1;
            let e = per_path.entry(route.path).or_default();
            e.0 += 1;
            e.1 += a;
            e.2 += b;
            let f0 = route.frenet[w.current];
            let bucket = match f0.d.abs() {
                x if x < 0.5 => 0,
                x if x < 1.0 => 1,
                x if x < 2.0 => 2,
                _ => 3,
            };
            by_d[bucket].0 += 1;
            by_d[bucket].1 += a;
            by_d[bucket].2 += b;
            worst.push((
                b - a,
                format!(
                    "{} track {} frame {} path {} s {:.1}/{:.1} d {:.2} ridge {a:.2} ridge_path {b:.2}",
                    rec.name,
                    track.id,
                    track.points[w.current].frame,
                    route.path,
                    f0.s,
                    line.length(),
                    f0.d
                ),
            ));
        }
    }
    println!("samples {n}");
    println!(
        "frenet round trip along tracks (|d|<=5): max {rt_max:.4} m over {rt_n} points; future reconstruction max {recon_max:.4} m; max |d| {d_abs_max:.2}"
    );
    rt_bad.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("round trip > 1 cm: {} points", rt_bad.len());
    for (e, s) in rt_bad.iter().take(12) {
        println!("  {e:.3} m {s}");
    }
    println!(
        "second-difference RMS: cartesian {:.4} m, frenet {:.4} m",
        (j_cart / j_n as f64).sqrt(),
        (j_fren / j_n as f64).sqrt()
    );
    for (b, (n, c, f)) in cv1.iter().enumerate() {
        println!(
            "  1-step CV bucket {b} (|kd| <.02,.1,.3,>.3,|d|>5): n {n} cartesian {:.4} frenet {:.4} sum excess {:.1}",
            c / *n as f64,
            f / *n as f64,
            f - c
        );
    }
    print!("error by step ridge/ridge_path:");
    for k in [0, 4, 9, 14, 19, 24, 29] {
        print!(
            " {}:{:.3}/{:.3}",
            k + 1,
            by_step_plain[k] / n as f64,
            by_step_path[k] / n as f64
        );
    }
    println!();
    println!(
        "ADE ridge {:.4} ridge_path {:.4} ({:+.1} %)",
        by_step_plain.iter().sum::<f64>() / 30.0 / n as f64,
        by_step_path.iter().sum::<f64>() / 30.0 / n as f64,
        100.0 * (by_step_path.iter().sum::<f64>() / by_step_plain.iter().sum::<f64>() - 1.0)
    );
    for (m, name) in ["ridge", "ridge_path"].iter().enumerate() {
        println!(
            "{name}: mean |error| along / across travel: ADE {:.3} / {:.3}, FDE {:.3} / {:.3}",
            split_ade[m][0] / n as f64,
            split_ade[m][1] / n as f64,
            split_fde[m][0] / n as f64,
            split_fde[m][1] / n as f64
        );
    }
    println!(
        "oracle (ridge on arc length along the track's own driven line): ADE {:.3} FDE {:.3}",
        oracle_ade / n as f64,
        oracle_fde / n as f64
    );
    for (i, (c, a, b)) in by_d.iter().enumerate() {
        println!(
            "|d| now bucket {i} (<0.5, <1, <2, >=2 m): n {c} ridge {:.3} ridge_path {:.3} excess*n {:.1}",
            a / *c as f64,
            b / *c as f64,
            b - a
        );
    }
    println!("per path (n, ridge ADE, ridge_path ADE, excess*n):");
    let mut pp: Vec<_> = per_path.into_iter().collect();
    pp.sort_by(|a, b| {
        let ea = a.1.2 - a.1.1;
        let eb = b.1.2 - b.1.1;
        eb.total_cmp(&ea)
    });
    for (id, (c, a, b)) in pp.iter().take(15) {
        let p = emap.path(*id);
        println!(
            "  path {id:3} len {:6.1} n {c:5} ridge {:.3} ridge_path {:.3} excess {:.1}",
            p.length(),
            a / *c as f64,
            b / *c as f64,
            b - a
        );
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("worst samples:");
    for (_, s) in worst.iter().take(15) {
        println!("  {s}");
    }
    let _ = DVec2::ZERO;
    Ok(())
}

/// Cumulative arc length of a track's observed positions.
fn own_arc(track: &hatn_core::data::Track) -> Vec<f64> {
    let mut s = vec![0.0; track.points.len()];
    for i in 1..s.len() {
        s[i] = s[i - 1] + track.points[i].pos.distance(track.points[i - 1].pos);
    }
    s
}

fn oracle_xy(
    track: &hatn_core::data::Track,
    arc: &[f64],
    current: usize,
) -> Option<(Vec<f64>, Vec<f64>)> {
    let first = (current + 1).checked_sub(10)?;
    if current + 30 >= track.points.len() {
        return None;
    }
    let x = (first..current).map(|i| arc[i + 1] - arc[i]).collect();
    let y = (current..current + 30)
        .map(|i| arc[i + 1] - arc[i])
        .collect();
    Some((x, y))
}

fn cumulative_1d(a: &[f64], b: &[f64]) -> f64 {
    let (mut ea, mut eb, mut sum) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        ea += x;
        eb += y;
        sum += (ea - eb).abs();
    }
    sum / a.len().max(1) as f64
}

fn fit_oracle(
    recs: &[hatn_core::data::Recording],
) -> anyhow::Result<hatn_core::baselines::ridge::LinearModel> {
    let mut trainer = hatn_core::baselines::ridge::RidgeTrainer::new(9, 30, cumulative_1d);
    let n_val = recs.len().div_ceil(5);
    for (r, rec) in recs.iter().enumerate() {
        let arcs: Vec<Vec<f64>> = rec.tracks.iter().map(own_arc).collect();
        for w in windows(rec, 1) {
            if let Some((x, y)) = oracle_xy(&rec.tracks[w.track], &arcs[w.track], w.current) {
                trainer.add(&x, &y, r >= recs.len() - n_val);
            }
        }
    }
    Ok(trainer
        .finish()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?
        .model)
}

fn predict_oracle(
    model: &hatn_core::baselines::ridge::LinearModel,
    track: &hatn_core::data::Track,
    arc: &[f64],
    current: usize,
) -> Option<Vec<DVec2>> {
    let (x, _) = oracle_xy(track, arc, current)?;
    let y = model.predict(&x);
    let mut s = arc[current];
    Some(
        y.iter()
            .map(|ds| {
                s += ds;
                // The point of the observed track at arc length s (clamped to its end).
                let i = arc.partition_point(|&a| a <= s).clamp(1, arc.len() - 1);
                let t = ((s - arc[i - 1]) / (arc[i] - arc[i - 1]).max(1e-9)).clamp(0.0, 1.0);
                track.points[i - 1].pos.lerp(track.points[i].pos, t)
            })
            .collect(),
    )
}

/// Distance between a lanelet's bounds at the middle of its centreline.
fn lanelet_width(l: &hatn_core::map::Lanelet) -> f64 {
    let w = l.widths();
    w.get(w.len() / 2).copied().unwrap_or(0.0)
}
