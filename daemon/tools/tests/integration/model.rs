//! The learned model on simulated scenes: it can fit a handful of samples, reloads to identical
//! predictions, trains deterministically, and sees only the past.

use hatn::sim::{SceneKind, SimConfig, simulate};
use hatn_core::data::{Recording, windows};
use hatn_core::map::Map;
use hatn_core::scene::{Routing, SceneConfig, SemanticGraph, build_scene};
use hatn_model::burn::module::Module as _;
use hatn_model::burn::optim::AdamConfig;
use hatn_model::config::IntentionSignal;
use hatn_model::dataset::Sample;
use hatn_model::features::{edn_input, sgn_input};
use hatn_model::train::{
    EpochLog, Quiet, edn_step, fit_linear, fit_skip, sgn_step, train, train_from,
};
use hatn_model::{CpuBackend, Dataset, Hatn, HatnConfig};

/// burn's device seed is one generator per device for the whole process, so tests that
/// initialise weights take turns (as one `hatn train` process does by construction).
pub(crate) static DEVICE_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn scene(seed: u64, secs: f64) -> (Map, Recording) {
    let sim = simulate(&SimConfig {
        scene: SceneKind::Intersection,
        seed,
        duration_s: secs,
        ..SimConfig::default()
    })
    .expect("simulating");
    let map = Map::from_osm_str(&sim.scene_name, &sim.osm).expect("the simulated map loads");
    (map, sim.recording)
}

fn dataset(map: &Map, rec: &Recording, stride: usize) -> Dataset {
    let (d, _) = Dataset::build(
        map,
        std::slice::from_ref(rec),
        stride,
        &SceneConfig::default(),
        |_| {},
    );
    d
}

/// Rows with an insertion label beyond the ego's own DIA first (they exercise the attention).
fn handful(d: &Dataset, n: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..d.n).filter(|&i| d.label[i] > 0).take(n / 2).collect();
    let rest: Vec<usize> = (0..d.n)
        .filter(|i| !idx.contains(i))
        .take(n - idx.len())
        .collect();
    idx.extend(rest);
    idx
}

#[test]
fn a_tiny_model_overfits_a_handful_of_samples() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(3, 120.0);
    let d = dataset(&map, &rec, 10);
    assert!(d.n >= 8, "only {} samples", d.n);
    let idx = handful(&d, 8);
    let mut cfg = HatnConfig::tiny();
    cfg.train.sgn_lr = 1e-2;
    // Weigh the insertion term up: the goal NLL would otherwise take most of the few steps.
    cfg.sgn.beta = 5.0;
    let device = CpuBackend::Flex.device().autodiff();
    device.seed(7);
    let model = Hatn::new(cfg.clone(), device.clone());
    let (mut sgn, mut edn) = (model.sgn, model.edn);
    let mut o1 = AdamConfig::new().init();
    let mut o2 = AdamConfig::new().init();
    let goal: Vec<f32> = idx.iter().map(|&i| d.ego_goal[i]).collect();

    // The goal NLL may turn negative, so the SGN is judged on its insertion cross-entropy.
    let ce = |sgn: &hatn_model::net::Sgn| -> f64 {
        let n = hatn_model::model::nodes_in(&d, &idx);
        let out = sgn.valid().forward(&hatn_model::model::sgn_batch(
            &d,
            &idx,
            n,
            &CpuBackend::Flex.device(),
        ));
        let p = hatn_model::model::to_vec(out.insertion_logp).expect("tensor");
        let mut sum = 0.0;
        let mut labelled = 0u32;
        for (r, &i) in idx.iter().enumerate() {
            if let Ok(l) = usize::try_from(d.label[i]) {
                sum -= f64::from(p[r * n + l]);
                labelled += 1;
            }
        }
        sum / f64::from(labelled.max(1))
    };
    let ce0 = ce(&sgn);
    let mut edn0 = None;
    let mut edn_last = 0.0;
    for _ in 0..600 {
        sgn = sgn_step(sgn, &mut o1, &d, &idx, &cfg, &device).0;
        let (next, loss) = edn_step(edn, &mut o2, &d, &idx, goal.clone(), 1e-2, 0.0, &device);
        edn = next;
        edn0.get_or_insert(loss);
        edn_last = loss;
    }
    let ce1 = ce(&sgn);
    let edn0 = edn0.unwrap_or(f64::NAN);
    assert!(ce1 < ce0 / 10.0, "insertion CE {ce0} -> {ce1}");
    assert!(edn_last < edn0 / 10.0, "EDN loss {edn0} -> {edn_last}");
}

fn tiny_trained(d: &Dataset, seed: u64) -> Hatn {
    tiny_trained_with(d, seed, false)
}

/// [`tiny_trained`], with the EDN's skip path fitted before training when `skip`.
fn tiny_trained_with(d: &Dataset, seed: u64, skip: bool) -> Hatn {
    let mut cfg = HatnConfig::tiny();
    cfg.edn.skip = skip;
    cfg.edn.skip_after = false;
    cfg.edn.skip_gain = false;
    cfg.train.seed = seed;
    cfg.train.sgn_epochs = 1;
    cfg.train.edn_epochs = 1;
    cfg.train.edn_epochs_predicted_goal = 1;
    train(&cfg, d, d, CpuBackend::Flex, &mut Quiet, &mut |_| Ok(())).expect("training")
}

#[test]
fn same_seed_same_weights_and_a_saved_model_reloads_to_identical_predictions() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(5, 60.0);
    let d = dataset(&map, &rec, 10);
    assert!(d.n > 0);
    let idx: Vec<usize> = (0..d.n.min(64)).collect();
    let a = tiny_trained(&d, 11);
    let b = tiny_trained(&d, 11);
    let pa = a.predict(&d, &idx, 32).expect("predicting");
    assert_eq!(pa, b.predict(&d, &idx, 32).expect("predicting"));
    let c = tiny_trained(&d, 12);
    assert_ne!(pa, c.predict(&d, &idx, 32).expect("predicting"));

    let dir = tempfile::tempdir().expect("tempdir");
    a.save(dir.path()).expect("saving");
    let back = Hatn::load(dir.path(), CpuBackend::Flex.device()).expect("loading");
    assert_eq!(pa, back.predict(&d, &idx, 32).expect("predicting"));
    for p in &pa {
        let sum: f32 = p.insertion.iter().sum();
        assert!(
            (sum - 1.0).abs() < 1e-4,
            "insertion probabilities sum to {sum}"
        );
    }
}

/// The EDN's skip path is the least-squares fit of the training rows and stays so: training
/// moves only what the gradient reaches.
#[test]
fn the_skip_path_is_fitted_once_and_kept() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(6, 60.0);
    let d = dataset(&map, &rec, 10);
    assert!(d.n > 0);
    let (w, b) = fit_skip(&d).expect("fitting");
    assert!(w.iter().all(|v| v.is_finite()) && w.iter().any(|&v| v != 0.0));
    let model = tiny_trained_with(&d, 13, true);
    let mut file = model.weight_file().expect("exporting");
    let n = hatn_types::T_H * hatn_model::features::EDN_IN;
    let shape = [n, 2 * hatn_types::T_F];
    assert_eq!(file.take("edn.skip.weight", &shape).expect("a skip"), w);
    assert_eq!(file.take("edn.skip.bias", &shape[1..]).expect("a bias"), b);
}

/// The linear fallback is the least-squares fit of the training rows alone, written to the
/// served weights and read back from them.
#[test]
fn the_linear_fallback_is_fitted_on_the_training_rows_and_saved() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(6, 60.0);
    let d = dataset(&map, &rec, 10);
    assert!(d.n > 0);
    let fitted = fit_linear(&d).expect("fitting");
    assert!(fitted.0.iter().any(|&v| v != 0.0));
    let model = tiny_trained(&d, 13);
    assert!(model.config.edn.linear && model.config.edn.linear_blend > 0.0);
    assert_eq!(model.linear.as_ref(), Some(&fitted));
    let dir = tempfile::tempdir().expect("tempdir");
    model.save(dir.path()).expect("saving");
    let back = Hatn::load(dir.path(), CpuBackend::Flex.device()).expect("loading");
    assert_eq!(back.linear, model.linear);
    hatn_core::learned::LearnedModel::load(dir.path()).expect("the served copy loads");
}

/// `edn.skip_after` (with `skip_gain`): the EDN trains exactly as without a skip path, which
/// is then fitted with the gains to what it leaves; the result saves, reloads and serves as
/// trained.
#[test]
fn a_skip_path_fitted_after_training_leaves_the_rest_as_trained() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(6, 60.0);
    let d = dataset(&map, &rec, 10);
    assert!(d.n > 0);
    let plain = tiny_trained(&d, 17);
    let mut cfg = plain.config.clone();
    cfg.edn.skip = true;
    cfg.edn.skip_after = true;
    cfg.edn.skip_gain = true;
    let mut stages = Vec::new();
    let after = train(&cfg, &d, &d, CpuBackend::Flex, &mut Quiet, &mut |l| {
        stages.push(l.stage);
        Ok(())
    })
    .expect("training");
    assert_eq!(stages.last(), Some(&"skip_after"));
    let (a, mut b) = (
        plain.weight_file().expect("exporting"),
        after.weight_file().expect("exporting"),
    );
    let n = hatn_types::T_H * hatn_model::features::EDN_IN;
    let skip = b
        .take("edn.skip.weight", &[n, 2 * hatn_types::T_F])
        .expect("a skip");
    assert!(skip.iter().all(|v| v.is_finite()) && skip.iter().any(|&v| v != 0.0));
    b.take("edn.skip.bias", &[2 * hatn_types::T_F])
        .expect("a bias");
    let gain = b.take("edn.gain", &[2 * hatn_types::T_F]).expect("gains");
    assert!(gain.iter().all(|v| v.is_finite()) && gain.iter().any(|&v| v != 1.0));
    // Everything else is exactly the EDN (and SGN) trained without a skip path.
    assert_eq!(a.tensors, b.tensors);
    let idx: Vec<usize> = (0..d.n.min(64)).collect();
    assert_served_matches_burn(&after, &d, &idx);
    let dir = tempfile::tempdir().expect("tempdir");
    after.save(dir.path()).expect("saving");
    let back = Hatn::load(dir.path(), CpuBackend::Flex.device()).expect("loading");
    assert_eq!(back.config, cfg);
    assert_eq!(
        after.predict(&d, &idx, 32).expect("predicting"),
        back.predict(&d, &idx, 32).expect("predicting")
    );
}

/// `--sgn-from`: the SGN comes over unchanged and only the EDN trains; an SGN trained with
/// other settings is refused.
#[test]
fn an_sgn_taken_from_another_model_is_kept() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(7, 60.0);
    let d = dataset(&map, &rec, 10);
    let source = tiny_trained(&d, 21);
    let dir = tempfile::tempdir().expect("tempdir");
    source.save(dir.path()).expect("saving");
    let mut cfg = source.config.clone();
    cfg.train.seed = 22;
    let from_source = |cfg: &HatnConfig, log: &mut dyn FnMut(&EpochLog) -> anyhow::Result<()>| {
        train_from(
            cfg,
            &d,
            &d,
            CpuBackend::Flex,
            Some(dir.path()),
            &mut Quiet,
            log,
        )
    };
    let log = std::cell::Cell::new(0);
    let model = from_source(&cfg, &mut |l| {
        assert_ne!(l.stage, "sgn", "the SGN trained");
        log.set(log.get() + 1);
        Ok(())
    })
    .expect("training the EDN only");
    assert!(log.get() > 0);
    let sgn = |m: &Hatn| {
        let mut w = m.weight_file().expect("exporting");
        w.take("sgn.f1_out.weight", &[16, 1]).expect("a weight")
    };
    assert_eq!(sgn(&model), sgn(&source));
    cfg.sgn.rnn_hidden += 1;
    match from_source(&cfg, &mut |_| Ok(())) {
        Ok(_) => panic!("an SGN of another size was taken"),
        Err(e) => assert!(format!("{e:#}").contains("other settings"), "{e:#}"),
    }
}

#[test]
fn a_mismatched_model_directory_is_one_clear_error() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let device = CpuBackend::Flex.device();
    let small = Hatn::new(HatnConfig::tiny(), device.clone());
    small.save(dir.path()).expect("saving");
    // Sizes in config.json that the weights do not have.
    HatnConfig::default()
        .save(&dir.path().join(hatn_model::model::CONFIG_FILE))
        .expect("writing the config");
    let err = Hatn::load(dir.path(), device.clone())
        .err()
        .expect("refused");
    assert!(format!("{err:#}").contains("does not match"), "{err:#}");
    let missing = Hatn::load(&dir.path().join("nope"), device)
        .err()
        .expect("refused");
    assert!(
        format!("{missing:#}").contains("no model directory"),
        "{missing:#}"
    );
}

/// Cuts every track of a recording after `frame`: what an online system has seen by then.
fn up_to(rec: &Recording, frame: i64) -> Recording {
    let mut out = rec.clone();
    for t in &mut out.tracks {
        t.points.retain(|p| p.frame <= frame);
    }
    out
}

#[test]
fn features_come_from_the_past_only() {
    let (map, rec) = scene(9, 90.0);
    let mut routing = Routing::inferred(&map, &rec);
    let mut checked = 0;
    let mut with_conflicts = 0;
    for w in windows(&rec, 10).into_iter().step_by(7).take(40) {
        let Some(scene_full) = build_scene(&mut routing, w, &SceneConfig::default()) else {
            continue;
        };
        let full = Sample::of(
            &routing,
            &scene_full,
            &SemanticGraph::from_scene(&scene_full, &routing),
        )
        .expect("a sample");
        // The same instant in a recording that ends there, as the daemon's history sees it.
        let past = up_to(&rec, scene_full.frame);
        let mut r2 = Routing::inferred(&map, &past);
        let s2 =
            build_scene(&mut r2, w, &SceneConfig::default()).expect("same route from the past");
        let g2 = SemanticGraph::from_scene(&s2, &r2);
        assert_eq!(full.sgn, sgn_input(&g2), "SGN input at frame {}", s2.frame);
        let track = &past.tracks[w.track];
        let first = w.current + 1 - hatn_types::T_H;
        let edn = edn_input(
            &map.path(s2.route.path).line,
            &track.points[first..=w.current],
            &s2.route.frenet[first..=w.current],
        )
        .expect("an EDN input");
        assert_eq!(full.edn, edn, "EDN input at frame {}", s2.frame);
        checked += 1;
        with_conflicts += usize::from(!s2.conflicts.is_empty());
    }
    assert!(
        checked >= 10 && with_conflicts > 0,
        "{checked} checked, {with_conflicts} with conflicts"
    );
}

/// The served forward pass (plain f32, `weights.safetensors`) against burn's on the same weights.
fn assert_served_matches_burn(model: &Hatn, d: &Dataset, idx: &[usize]) {
    use hatn_core::learned::LearnedModel;
    use hatn_core::learned::features::SgnInput;
    use hatn_core::learned::net::Scratch;
    use hatn_core::scene::MAX_NODES;
    let served = LearnedModel::from_weights(
        model.config.clone(),
        model.weight_file().expect("exporting"),
    )
    .expect("the exported weights load");
    let burn = model.predict(d, idx, 32).expect("predicting");
    let mut s = Scratch::default();
    let per = MAX_NODES * hatn_types::T_H * hatn_core::learned::features::SGN_IN;
    let edn_row = Dataset::EDN_ROW;
    let mut worst_pos = 0.0f32;
    for (p, &i) in burn.iter().zip(idx) {
        let sgn = SgnInput {
            abs: d.abs[i * per..(i + 1) * per].to_vec(),
            rel: d.rel[i * per..(i + 1) * per].to_vec(),
            node: d.node[i * MAX_NODES..(i + 1) * MAX_NODES].to_vec(),
            candidate: d.candidate[i * MAX_NODES..(i + 1) * MAX_NODES].to_vec(),
        };
        let (intention, inc) = served.predict(&sgn, &d.edn[i * edn_row..(i + 1) * edn_row], &mut s);
        for (a, b) in intention.insertion.iter().zip(&p.insertion) {
            assert!((a - b).abs() < 1e-4, "insertion {a} vs {b}");
        }
        assert!(
            (intention.goal_mean_m() - p.goal_m).abs() < 1e-3,
            "goal {} vs {}",
            intention.goal_mean_m(),
            p.goal_m
        );
        // Positions along the path are the running sums of the increments.
        let (mut sa, mut sb) = ([0.0f32; 2], [0.0f32; 2]);
        for k in 0..hatn_types::T_F {
            for c in 0..2 {
                sa[c] += inc[2 * k + c];
                sb[c] += p.increments[2 * k + c];
            }
            worst_pos = worst_pos.max(((sa[0] - sb[0]).powi(2) + (sa[1] - sb[1]).powi(2)).sqrt());
        }
    }
    assert!(
        worst_pos < 1e-4,
        "served and burn positions differ by {worst_pos} m"
    );
}

#[test]
fn the_served_forward_pass_matches_burn() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (map, rec) = scene(4, 90.0);
    let d = dataset(&map, &rec, 5);
    assert!(d.n > 20, "only {} samples", d.n);
    let idx: Vec<usize> = (0..d.n).collect();
    // Trained a little (weights away from their initialisation), default sizes and tiny ones.
    assert_served_matches_burn(&tiny_trained(&d, 3), &d, &idx);
    assert_served_matches_burn(&tiny_trained_with(&d, 3, true), &d, &idx);
    let device = CpuBackend::Flex.device();
    device.seed(5);
    assert_served_matches_burn(&Hatn::new(HatnConfig::default(), device.clone()), &d, &idx);
    // The ablations of `hatn train` are served as trained.
    // (`goal_from_speed` on: the goal's centre is read from the input the same way on both
    // sides.)
    for (temporal, intention, skip, goal_from_speed) in [
        (false, IntentionSignal::Goal, false, false),
        (true, IntentionSignal::None, false, false),
        (true, IntentionSignal::GoalTime, true, false),
        (true, IntentionSignal::GoalTime, false, true),
    ] {
        let mut cfg = HatnConfig::tiny();
        cfg.sgn.temporal = temporal;
        cfg.sgn.goal_from_speed = goal_from_speed;
        cfg.edn.intention = intention;
        cfg.edn.skip = skip;
        cfg.edn.skip_gain = skip;
        assert_served_matches_burn(&Hatn::new(cfg, device.clone()), &d, &idx);
    }
}

#[test]
fn a_saved_model_serves_from_its_weight_file() {
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let model = Hatn::new(HatnConfig::tiny(), CpuBackend::Flex.device());
    model.save(dir.path()).expect("saving");
    hatn_core::learned::LearnedModel::load(dir.path()).expect("the served copy loads");
    // A config that does not match the weights is refused by name.
    HatnConfig::default()
        .save(&dir.path().join(hatn_model::model::CONFIG_FILE))
        .expect("writing the config");
    let err = hatn_core::learned::LearnedModel::load(dir.path()).expect_err("refused");
    assert!(format!("{err:#}").contains("does not match"), "{err:#}");
    // The old format under the new name is refused by the file's name, with the way out.
    std::fs::write(
        dir.path().join(hatn_model::model::WEIGHTS_FILE),
        b"HATNWTS1\x01",
    )
    .expect("writing");
    let err = hatn_core::learned::LearnedModel::load(dir.path()).expect_err("refused");
    let err = format!("{err:#}");
    assert!(
        err.contains("weights.safetensors") && err.contains("hatn convert-model"),
        "{err}"
    );
}
