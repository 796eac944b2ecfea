//! The evaluation's result as the paper's Table 2 (text) and as one JSON object.

use std::fmt::Write as _;

use serde_json::{Value, json};

use super::metrics::ErrorSummary;
use super::{EvalAccumulator, GraphStats, Method, ModeStats, RouteStats};
use crate::baselines::RidgeModels;
use crate::scene::RouteMode;

/// What one `hatn eval` measured.
#[derive(Debug, Clone)]
pub struct EvalReport {
    pub map: String,
    pub recordings: usize,
    pub route: RouteMode,
    pub stride: usize,
    pub samples: usize,
    pub skipped_unassigned: usize,
    pub route_fallbacks: usize,
    pub route_mismatches: usize,
    pub routes: RouteStats,
    /// The learned model's modes (empty without a model).
    pub modes: ModeStats,
    pub path_cv_fallbacks: usize,
    pub graphs: GraphStats,
    /// Per method of [`Method::ALL`]; `None` where not run.
    pub methods: Vec<Option<ErrorSummary>>,
    pub error_by_step: Vec<Option<Vec<f64>>>,
    pub insertion_accuracy: Option<f64>,
    /// Insertion accuracy over the graphs with a choice (a candidate beyond the ego's own DIA).
    pub insertion_accuracy_with_choice: Option<f64>,
    pub goal_ade_m: Option<f64>,
    /// The linear fallback's mean served weight over the scored samples (`learned::fallback`).
    pub fallback_weight_mean: Option<f64>,
    /// Samples the learned model could not take (scored as path_cv in its column).
    pub model_fallbacks: usize,
    /// How the linear baselines were fitted, when they were.
    pub ridge: Option<RidgeInfo>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RidgeInfo {
    pub plain_alpha: f64,
    pub plain_train: usize,
    pub plain_validation: usize,
    pub plain_validation_ade: f64,
    pub path_alpha: f64,
    pub path_train: usize,
    pub path_validation: usize,
    pub path_validation_ade: f64,
    /// ridge_path's stop-line correction (α, train windows, validation ADE with it), if fitted.
    pub path_stop: Option<(f64, usize, f64)>,
}

impl RidgeInfo {
    pub fn of(m: &RidgeModels) -> Self {
        Self {
            plain_alpha: m.plain.alpha,
            plain_train: m.plain.train_samples,
            plain_validation: m.plain.validation_samples,
            plain_validation_ade: m.plain.validation_ade,
            path_alpha: m.path.alpha,
            path_train: m.path.train_samples,
            path_validation: m.path.validation_samples,
            path_validation_ade: m.path.validation_ade,
            path_stop: m
                .path_stop
                .as_ref()
                .map(|f| (f.alpha, f.train_samples, f.validation_ade)),
        }
    }
}

impl EvalReport {
    pub fn new(
        map: String,
        recordings: usize,
        route: RouteMode,
        stride: usize,
        acc: &EvalAccumulator,
        ridge: Option<&RidgeModels>,
    ) -> Self {
        Self {
            map,
            recordings,
            route,
            stride,
            samples: acc.samples,
            skipped_unassigned: acc.skipped_unassigned,
            route_fallbacks: acc.route_fallbacks,
            route_mismatches: acc.route_mismatches,
            routes: acc.routes,
            modes: acc.modes,
            path_cv_fallbacks: acc.path_cv_fallbacks,
            graphs: acc.graphs.clone(),
            methods: acc
                .errors
                .iter()
                .map(|e| e.as_ref().map(|e| e.summary()))
                .collect(),
            error_by_step: acc
                .errors
                .iter()
                .map(|e| e.as_ref().map(|e| e.by_step()))
                .collect(),
            insertion_accuracy: acc.intention.accuracy(),
            insertion_accuracy_with_choice: acc.intention.accuracy_with_choice(),
            goal_ade_m: acc.intention.goal_ade_m(),
            fallback_weight_mean: acc.intention.fallback_weight_mean(),
            model_fallbacks: acc.intention.fallbacks,
            ridge: ridge.map(RidgeInfo::of),
        }
    }

    fn run_methods(&self) -> Vec<(Method, ErrorSummary)> {
        Method::ALL
            .iter()
            .zip(&self.methods)
            .filter_map(|(&m, s)| s.map(|s| (m, s)))
            .collect()
    }

    /// The per-step mean errors of the methods that ran, for plotting.
    pub fn step_series(&self) -> Vec<(String, Vec<f64>)> {
        Method::ALL
            .iter()
            .zip(&self.error_by_step)
            .filter_map(|(m, s)| s.clone().map(|s| (m.title().to_owned(), s)))
            .collect()
    }

    /// The paper's Table 2 layout plus the sample counts.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let methods = self.run_methods();
        let route = super::route_name(self.route);
        let _ = writeln!(
            out,
            "{}: {} recordings, stride {}, {} routes",
            self.map, self.recordings, self.stride, route
        );
        let _ = writeln!(
            out,
            "samples: {} scored, {} skipped (track without an assigned path); {} with at least one DIA beyond the ego's own",
            self.samples, self.skipped_unassigned, self.graphs.with_interaction
        );
        if self.route == RouteMode::Inferred {
            let _ = writeln!(
                out,
                "inferred routes: {} samples without a route (map methods fell back to CV), {} on a route other than the driven one over the next 3 s",
                self.route_fallbacks, self.route_mismatches
            );
        }
        let _ = writeln!(
            out,
            "path_cv: routes inferred from the past in both modes; {} samples without a path (CV)",
            self.path_cv_fallbacks
        );
        let pct =
            |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |x| format!("{:.1} %", 100.0 * x));
        let r = &self.routes;
        let _ = writeln!(
            out,
            "route inference against the driven route over the next 3 s ({} samples): top-1 {}, top-3 {}, among the served modes {}",
            r.samples,
            pct(r.top1_accuracy()),
            pct(r.top3_accuracy()),
            pct(r.in_served_modes_rate())
        );
        let m = &self.modes;
        if m.samples > 0 {
            let num = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |x| format!("{x:.3}"));
            let _ = writeln!(
                out,
                "HATN modes ({} samples): minADE 3s {} m, minFDE 3s {} m, miss rate (FDE > {} m) mode 0 {} best mode {}, driven route NLL {}",
                m.samples,
                num(m.min_ade()),
                num(m.min_fde()),
                super::MISS_M,
                pct(m.miss_rate_mode0()),
                pct(m.miss_rate_best()),
                num(m.route_nll())
            );
        }
        const CELL: usize = 15;
        let _ = write!(out, "{:<7}{:<9}", "Metric", "Horizon");
        for (m, _) in &methods {
            let _ = write!(out, "{:>CELL$}", m.title());
        }
        out.push('\n');
        type Pick = fn(&ErrorSummary) -> (f64, f64);
        let rows: [(&str, &str, Pick); 4] = [
            ("ADE", "3s", |s| (s.ade_3s, s.ade_3s_std)),
            ("ADE", "0.3s", |s| (s.ade_0_3s, s.ade_0_3s_std)),
            ("FDE", "3s", |s| (s.fde_3s, s.fde_3s_std)),
            ("FDE", "0.3s", |s| (s.fde_0_3s, s.fde_0_3s_std)),
        ];
        for (metric, horizon, pick) in rows {
            let _ = write!(out, "{metric:<7}{horizon:<9}");
            for (_, s) in &methods {
                let (mean, std) = pick(s);
                let _ = write!(out, "{:>CELL$}", format!("{mean:.3} ± {std:.3}"));
            }
            out.push('\n');
        }
        // ADE at 3 s split along and across the true direction of travel (means only).
        type PickMean = fn(&ErrorSummary) -> f64;
        let split: [(&str, PickMean); 2] = [
            ("along", |s| s.ade_along_3s),
            ("across", |s| s.ade_across_3s),
        ];
        for (label, pick) in split {
            let _ = write!(out, "{:<7}{:<9}", "ADE", format!("3s {label}"));
            for (_, s) in &methods {
                let _ = write!(out, "{:>CELL$}", format!("{:.3}", pick(s)));
            }
            out.push('\n');
        }
        let opt = |v: Option<f64>, unit: &str| {
            v.map_or_else(|| "n/a (no model)".to_owned(), |x| format!("{x:.3}{unit}"))
        };
        let _ = writeln!(
            out,
            "insertion accuracy: {} (graphs with a choice: {})   goal ADE: {}",
            opt(self.insertion_accuracy, ""),
            opt(self.insertion_accuracy_with_choice, ""),
            opt(self.goal_ade_m, " m")
        );
        if let Some(w) = self.fallback_weight_mean {
            let _ = writeln!(
                out,
                "HATN: linear fallback served at a mean weight of {w:.3}"
            );
        }
        if self.methods.last().is_some_and(Option::is_some) {
            let _ = writeln!(
                out,
                "HATN: {} samples it could not take, scored as path_cv (hatnd's fallback)",
                self.model_fallbacks
            );
        }
        let g = &self.graphs;
        let _ = writeln!(
            out,
            "graphs: nodes per graph {}; labels by node {} ({} extrapolated past a track's end); {} truncated to {} nodes ({} lost their label)",
            histogram(&g.node_histogram),
            histogram(&g.label_histogram),
            g.labels_extrapolated,
            g.truncated,
            crate::scene::MAX_NODES,
            g.labels_dropped
        );
        if let Some(r) = &self.ridge {
            let _ = writeln!(
                out,
                "ridge fit: alpha {:e} ({} train, {} validation windows, validation ADE {:.3} m); ridge_path: alpha {:e} ({} train, {} validation, validation ADE {:.3} m)",
                r.plain_alpha,
                r.plain_train,
                r.plain_validation,
                r.plain_validation_ade,
                r.path_alpha,
                r.path_train,
                r.path_validation,
                r.path_validation_ade
            );
            match r.path_stop {
                Some((alpha, train, ade)) => {
                    let _ = writeln!(
                        out,
                        "ridge_path's full-stop correction: alpha {alpha:e} ({train} train windows on paths with full stops, validation ADE {ade:.3} m there)"
                    );
                }
                None => {
                    let _ = writeln!(
                        out,
                        "ridge_path's full-stop correction: none (no fit path has a full stop)"
                    );
                }
            }
        }
        out
    }

    /// `{"samples": n, "methods": {"cv": {...}, ..., "hatn": null}, "insertion_accuracy": ...,
    /// "goal_ade_m": ..., ...}`; methods not run are `null`.
    pub fn json(&self) -> Value {
        let mut methods = serde_json::Map::new();
        for (m, s) in Method::ALL.iter().zip(&self.methods) {
            methods.insert(
                m.key().to_owned(),
                s.map_or(Value::Null, |s| {
                    serde_json::to_value(s).unwrap_or(Value::Null)
                }),
            );
        }
        let g = &self.graphs;
        json!({
            "map": self.map,
            "recordings": self.recordings,
            "route": super::route_name(self.route),
            "stride": self.stride,
            "samples": self.samples,
            "skipped_unassigned": self.skipped_unassigned,
            "samples_with_interaction": g.with_interaction,
            "route_fallbacks": self.route_fallbacks,
            "route_mismatches": self.route_mismatches,
            "route_inference": {
                "samples": self.routes.samples,
                "top1_accuracy": self.routes.top1_accuracy(),
                "top3_accuracy": self.routes.top3_accuracy(),
                "driven_in_served_modes": self.routes.in_served_modes_rate(),
            },
            "modes": (self.modes.samples > 0).then(|| json!({
                "samples": self.modes.samples,
                "min_ade_3s": self.modes.min_ade(),
                "min_fde_3s": self.modes.min_fde(),
                "miss_rate_mode0": self.modes.miss_rate_mode0(),
                "miss_rate_best": self.modes.miss_rate_best(),
                "miss_threshold_m": super::MISS_M,
                "route_nll": self.modes.route_nll(),
            })),
            "path_cv_fallbacks": self.path_cv_fallbacks,
            "methods": methods,
            "insertion_accuracy": self.insertion_accuracy,
            "insertion_accuracy_with_choice": self.insertion_accuracy_with_choice,
            "goal_ade_m": self.goal_ade_m,
            "fallback_weight_mean": self.fallback_weight_mean,
            "model_fallbacks": self.model_fallbacks,
            "graphs": {
                "node_histogram": g.node_histogram,
                "label_histogram": g.label_histogram,
                "labels_extrapolated": g.labels_extrapolated,
                "truncated": g.truncated,
                "labels_dropped": g.labels_dropped,
            },
            "ridge_fit": self.ridge.map(|r| json!({
                "ridge": {"alpha": r.plain_alpha, "train": r.plain_train,
                          "validation": r.plain_validation, "validation_ade": finite(r.plain_validation_ade)},
                "ridge_path": {"alpha": r.path_alpha, "train": r.path_train,
                               "validation": r.path_validation, "validation_ade": finite(r.path_validation_ade)},
                "ridge_path_full_stop": r.path_stop.map(|(alpha, train, ade)| json!({
                    "alpha": alpha, "train": train, "validation_ade": finite(ade)})),
            })),
        })
    }
}

fn finite(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// `[0: 12, 1: 30, ...]`, skipping empty bins.
fn histogram(h: &[usize]) -> String {
    let parts: Vec<String> = h
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > 0)
        .map(|(i, n)| format!("{i}:{n}"))
        .collect();
    format!("[{}]", parts.join(" "))
}
