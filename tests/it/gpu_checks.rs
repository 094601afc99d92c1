//! The GPU engine: the WGSL validated by naga with struct sizes against the Rust twins (no
//! adapter needed), and GPU (float32) against CPU (float64) on the same instances for
//! every controller and both transmissions, on whatever adapter there is (lavapipe in
//! CI). A missing adapter fails these tests loudly; it never skips them.

use mc_study::analysis::verify::{self, RTOL};
use mc_study::engine::Batch;
use mc_study::engine::gpu::{Dispatch, Gpu, LLVMPIPE_LOOP_BUDGET, samples_within, steps_within};
use mc_study::engine::layout::{
    BINDINGS, GpuArm, GpuInstance, GpuNominal, GpuParams, GpuState, STEP_WGSL, WORKGROUP_SIZE,
    shader_source,
};
use mc_study::model::ControllerKind;

use crate::common::study;

#[test]
fn shader_validates_and_its_structs_match_the_rust_layout() {
    let src = shader_source();
    let module =
        naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(&src)));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module);
    if let Err(e) = info {
        panic!("{}", e.emit_to_string(&src));
    }
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    // Every shared struct: the same name, size, field names, order and byte offsets.
    let check = |name: &str, size: usize, fields: &[(&str, usize)]| {
        let (h, t) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no struct {name} in the shader"));
        assert_eq!(layouter[h].size as usize, size, "size of {name}");
        let naga::TypeInner::Struct { members, .. } = &t.inner else {
            panic!("{name} is not a struct");
        };
        let wgsl: Vec<(&str, usize)> = members
            .iter()
            .map(|m| (m.name.as_deref().unwrap_or("?"), m.offset as usize))
            .collect();
        assert_eq!(wgsl, fields, "fields and offsets of {name}");
    };
    check("GpuParams", size_of::<GpuParams>(), &GpuParams::fields());
    check("GpuArm", size_of::<GpuArm>(), &GpuArm::fields());
    check("GpuNominal", size_of::<GpuNominal>(), &GpuNominal::fields());
    check(
        "GpuInstance",
        size_of::<GpuInstance>(),
        &GpuInstance::fields(),
    );
    check("GpuState", size_of::<GpuState>(), &GpuState::fields());
    // The constants come from the host: the workgroup size the host divides by, and one
    // binding per buffer, numbered as the host binds them.
    let ep = &module.entry_points[0];
    // The workgroup size is the override WG, whose default is the host's WORKGROUP_SIZE.
    assert!(
        ep.workgroup_size_overrides
            .is_some_and(|o| o[0].is_some() && o[1].is_none() && o[2].is_none()),
        "@workgroup_size(WG)"
    );
    let o = module
        .overrides
        .iter()
        .find(|(_, o)| o.name.as_deref() == Some("WG"))
        .expect("override WG")
        .1;
    let mut init = o.init.expect("a default");
    if let naga::Expression::Constant(c) = module.global_expressions[init] {
        init = module.constants[c].init;
    }
    assert!(
        matches!(
            module.global_expressions[init],
            naga::Expression::Literal(naga::Literal::U32(w)) if w == WORKGROUP_SIZE
        ),
        "WG defaults to {:?}",
        module.global_expressions[init]
    );
    let mut bound: Vec<u32> = module
        .global_variables
        .iter()
        .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
        .collect();
    bound.sort();
    assert_eq!(bound, (0..BINDINGS.len() as u32).collect::<Vec<_>>());
    // The shader file itself names no binding number or workgroup size of its own.
    assert!(!STEP_WGSL.contains("@binding(0") && !STEP_WGSL.contains("workgroup_size(6"));
}

/// lavapipe uses every core: the GPU tests take turns.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn gpu() -> Gpu {
    Gpu::open(None).unwrap_or_else(|e| panic!("the GPU tests need a wgpu adapter (lavapipe: apt-get install mesa-vulkan-drivers libvulkan1): {e}"))
}

/// GPU against CPU on every job of `text`; returns the report.
fn compare(text: &str) -> verify::Report {
    compare_with(text, |_| {}, false)
}

/// As [`compare`], after `tweak` adjusts the device (to force batches or a 2-D grid), by
/// distributions if `dist`.
fn compare_with(text: &str, tweak: impl Fn(&mut Gpu), dist: bool) -> verify::Report {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let s = study(text);
    let mut g = gpu();
    tweak(&mut g);
    let batch = Batch::all(&s).unwrap();
    let got = g.run(&batch, &|_| {}).unwrap();
    let want = mc_study::engine::cpu::run(&batch, 0, &|_| {}).unwrap();
    let r = if dist {
        verify::compare_distributions(&got, &want)
    } else {
        verify::compare(&got, &want, None)
    };
    eprintln!("{} on {}:\n{r}", s.name, g.adapter);
    if !r.pass {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/out");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join(format!("{}.txt", s.name)),
            format!("gpu:\n{got:#?}\ncpu:\n{want:#?}\n"),
        )
        .unwrap();
    }
    r
}

#[test]
fn gpu_matches_cpu_for_every_controller_and_both_transmissions() {
    for transmission in ["backlash", "rigid"] {
        // 0.3 s = 300 samples: longer than the window sums' re-forming period (250).
        let r = compare(&format!(
            "[study]\nname = \"gpu_{transmission}\"\nsamples = 2\n[sim]\nduration = 0.3\nwindow = 0.15\n[plant]\ntransmission = \"{transmission}\"\n[controller]\nassumed_delay = \"true\"\n[sweep]\n\"plant.delay\" = [0.0, 0.0237, 0.05]\n[random]\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.5, max = 0.7 }}\n\"plant.ka\" = {{ dist = \"uniform\", min = 0.9, max = 1.1 }}\n"
        ));
        assert!(r.pass, "{r}");
        assert_eq!(r.n, 6 * ControllerKind::ALL.len(), "every controller");
        // The precision reached (docs/engines.md): per-instance relative differences of 3e-6 to
        // 6e-6 on these runs; a regression of the shader's deviation coordinates shows here.
        let worst = r.metrics.iter().map(|d| d.max_rel).fold(0.0, f64::max);
        assert!(worst < 1e-4, "worst relative difference {worst:e}");
    }
}

#[test]
fn gpu_results_do_not_depend_on_where_dispatches_begin() {
    // Backlash active (rounding-sensitive, docs/model.md §4a), a 50-sample predictor window and
    // 600 samples: cut into dispatches of 1, 7 and 600 samples and as timed, the runs must
    // agree bit for bit, as the state carries everything (the window sums included).
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let s = study(
        "[study]\nname = \"gpu_cuts\"\nsamples = 70\n[sim]\nduration = 0.6\nwindow = 0.3\n[plant]\ndelay = 0.05\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.005 }\n\"plant.m2\" = { dist = \"uniform\", min = 0.45, max = 0.75 }\n",
    );
    let batch = Batch::all(&s).unwrap();
    let mut g = gpu();
    // On llvmpipe its loop limit caps a dispatch at 143 samples here.
    let cap = g
        .loop_budget
        .map_or(600, |b| samples_within(b, 10, 5, 50).unwrap());
    let mut run = |d: Dispatch| {
        g.dispatch = d;
        let m = g.run(&batch, &|_| {}).unwrap();
        (format!("{m:?}"), g.last_run_stats().dispatches)
    };
    let (base, n600) = run(Dispatch::Fixed(600));
    assert_eq!(n600, 600usize.div_ceil(cap));
    for d in [
        Dispatch::Fixed(1),
        Dispatch::Fixed(7),
        Dispatch::Timed(0.05),
    ] {
        let (m, n) = run(d);
        assert!(m == base, "{d:?} changed the results");
        match d {
            Dispatch::Fixed(k) => assert_eq!(n, 600usize.div_ceil(k.min(cap))),
            _ => assert!(n >= 2, "{n}"),
        }
    }
}

/// 2000 plant steps per sample: more than one sample's loops fit llvmpipe's limit.
const R2000: &str =
    "[study]\nname = \"gpu_r2000\"\ncontrollers = [\"adrc\"]\n[sim]\nduration = 0.01\nh = 5e-7\n";

#[test]
fn gpu_keeps_each_dispatch_within_the_drivers_loop_limit() {
    // 1000 samples of 40 plant steps: asked for in one dispatch, an invocation would run
    // some 70 000 loop iterations, past llvmpipe's silent limit of 65 535; the engine cuts
    // the dispatch so that the runs still match the CPU.
    let r = compare_with(
        "[study]\nname = \"gpu_loop_limit\"\nsamples = 2\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 1.0\nwindow = 0.5\nh = 2.5e-5\n[plant]\ndelay = 0.02\n[controller]\nassumed_delay = 0.02\n",
        |g| {
            g.dispatch = Dispatch::Fixed(1000);
            if g.software {
                assert_eq!(g.loop_budget, Some(LLVMPIPE_LOOP_BUDGET), "{}", g.adapter);
            }
        },
        false,
    );
    assert!(r.pass, "{r}");
    assert_eq!(r.n, 6);
    // The budget's own arithmetic: generous (every loop counted, unrolled or not), and
    // refusing a sample that cannot fit at all.
    // Counted by hand from the shader: per sample 2 + (5 + 1)² + 10 · 38 = 418 iterations,
    // 51 per re-forming of the window sums (two of them spare, one more per 250 samples)
    // and 51 for filling the v history at sample 0: 143 samples use
    // 153 + 143 · 418 + 0 = 59 927 ≤ 60 000, and 144 would use 60 345.
    let used = |n: u64| 3 * 51 + n * 418 + (n / 250) * 51;
    assert!(used(143) <= 60_000 && used(144) > 60_000);
    assert_eq!(samples_within(60_000, 10, 5, 50), Some(143));
    assert_eq!(samples_within(60_000, 2000, 5, 50), None);
    // The refusal's "at most N fit" is the edge of that arithmetic.
    let r_max = steps_within(60_000, 5, 50);
    assert!(samples_within(60_000, r_max, 5, 50).is_some(), "{r_max}");
    assert_eq!(samples_within(60_000, r_max + 1, 5, 50), None);
    // Where one sample cannot fit, the software adapter refuses the study, saying why.
    let g = gpu();
    if g.software {
        let s = study(R2000);
        let batch = Batch::of(&s, &[0]).unwrap();
        let e = g.run(&batch, &|_| {}).unwrap_err().to_string();
        assert!(
            e.contains("2000 plant steps per sample") && e.contains("--backend cpu"),
            "{e}"
        );
        // From the command line: a clear error, and no results or checkpoint left behind.
        let dir = tempfile::tempdir().unwrap();
        let p = crate::common::write(dir.path(), "r.toml", R2000);
        let out = dir.path().join("res");
        let o = crate::common::run(&[
            "run",
            p.to_str().unwrap(),
            "--backend",
            "gpu",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        assert!(crate::common::stderr(&o).contains("are too many for"));
        assert!(!out.exists() && !dir.path().join("res.partial").exists());
    }
}

#[test]
fn gpu_splits_work_into_batches_and_folds_the_grid() {
    // A binding limit of 130 instances forces three batches (130, 130, 40); at most one
    // workgroup per grid row forces the 2-D fold (3 rows) within each.
    let r = compare_with(
        "[study]\nname = \"gpu_batches\"\nsamples = 300\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.05\nwindow = 0.02\n[plant]\ndelay = 0.02\n[random]\n\"plant.ka\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n",
        |g| {
            g.max_binding = 130 * 360;
            g.max_groups_x = 1;
        },
        false,
    );
    assert!(r.pass, "{r}");
    assert_eq!(r.n, 300);
}

#[test]
fn gpu_matches_cpu_in_distribution_with_backlash() {
    let r = compare_with(
        "[study]\nname = \"gpu_backlash\"\nsamples = 96\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.5\nwindow = 0.25\n[plant]\ndelay = 0.05\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.005 }\n\"plant.m2\" = { dist = \"uniform\", min = 0.45, max = 0.75 }\n",
        |_| {},
        true,
    );
    assert!(r.pass, "{r}");
    assert!(!r.ks.is_empty());
}

#[test]
fn gpu_handles_batches_that_are_not_a_multiple_of_the_workgroup() {
    // 6·64 + 37 = 421 runs; conventional ADRC at 50 ms diverges, so verdicts are checked too.
    let r = compare(
        "[study]\nname = \"gpu_421\"\nsamples = 421\ncontrollers = [\"adrc\"]\n[sim]\nduration = 0.1\nwindow = 0.05\n[plant]\ndelay = 0.03\ncounts = 65536\n[random]\n\"plant.q_offset\" = { dist = \"uniform\", min = -0.02, max = 0.02 }\n",
    );
    assert!(r.pass, "{r}");
    assert_eq!(r.n, 421);
    let worst = r.metrics.iter().map(|d| d.max_rel).fold(0.0, f64::max);
    assert!(worst < RTOL, "{worst}");
}

#[test]
fn gpu_refuses_encoder_noise_with_a_clear_error() {
    let s = study("[study]\nname = \"n\"\n[plant]\nsigma_meas = 1e-4\n");
    let e = mc_study::engine::gpu::check_supported(&s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--backend cpu"), "{e}");
}

#[test]
fn run_on_the_gpu_backend_records_the_adapter_and_auto_explains_its_choice() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let p = crate::common::write(
        dir.path(),
        "g.toml",
        "[study]\nname = \"g\"\nsamples = 3\n[sim]\nduration = 0.1\n",
    );
    let out = dir.path().join("res");
    let o = crate::common::run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "gpu",
    ]);
    assert!(o.status.success(), "{}", crate::common::stderr(&o));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert!(m["backend"].as_str().unwrap().starts_with("gpu: "), "{m}");
    assert_eq!(m["precision"], "f32");
    let o = crate::common::run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "auto",
        "--force",
    ]);
    let err = crate::common::stderr(&o);
    assert!(o.status.success(), "{err}");
    let g = gpu();
    if g.software {
        assert!(
            err.contains("only a software adapter") && err.contains("CPU engine"),
            "{err}"
        );
    }
    let o = crate::common::run(&[
        "run",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "gpu",
        "--adapter",
        "no-such-gpu",
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = crate::common::stderr(&o);
    assert!(
        err.contains("no GPU adapter found matching `no-such-gpu`")
            && err.contains("--backend cpu"),
        "{err}"
    );
}

#[test]
fn gpu_trace_follows_the_cpu_trace() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    for controller in ["adrc_predictor", "adrc"] {
        let s = study(&format!(
            "[study]\nname = \"tr\"\ncontrollers = [\"{controller}\"]\n[sim]\nduration = 1.0\n[plant]\ndelay = 0.03\n"
        ));
        let spec = s.spec(0, s.controllers[0]);
        let table = s.reference_table::<f64>().unwrap();
        let mut cpu = Vec::new();
        let m = mc_study::model::simulate::<f64>(&spec, &s.sim_config(), &table, Some(&mut cpu));
        cpu.retain(|r| ((r.t / 1e-3).round() as u64).is_multiple_of(5));
        let batch = Batch::with_specs(&s, vec![spec.clone()]).unwrap();
        let (gm, tr) = gpu().run_traced(&batch, &|_| {}, 1, 5).unwrap();
        assert_eq!(tr.len(), 1);
        // adrc diverges at 30 ms: both traces stop at the same sample.
        assert_eq!(gm[0].diverged, m.diverged);
        assert_eq!(tr[0].len(), cpu.len(), "{controller}: rows");
        for (g, c) in tr[0].iter().zip(&cpu) {
            assert!((g.t - c.t).abs() < 1e-6);
            for j in 0..2 {
                // Bounded runs agree to float32 accuracy; a diverging one drifts apart as it grows.
                let tol = if m.diverged { 0.05 } else { 1e-4 };
                assert!(
                    (g.q[j] - c.q[j]).abs() < tol,
                    "{controller} t = {}: q{j} {} vs {}",
                    c.t,
                    g.q[j],
                    c.q[j]
                );
                assert!((g.p[j] - c.p[j]).abs() < tol, "end effector");
            }
        }
    }
}

#[test]
fn gpu_matches_cpu_on_the_double_integrator_plant() {
    // The linear nominal plant of the stability analysis, on both sides of the boundary
    // (conventional ADRC diverges at 30 ms), every controller.
    let r = compare(
        "[study]\nname = \"gpu_double_integrator\"\n[sim]\nduration = 0.5\nwindow = 0.25\n[plant]\nkind = \"double_integrator\"\numax = 1e6\n[controller]\nassumed_delay = \"true\"\n[sweep]\n\"plant.delay\" = [0.0, 0.0137, 0.03]\n",
    );
    assert!(r.pass, "{r}");
    assert_eq!(r.n, 3 * ControllerKind::ALL.len(), "every controller");
}

#[test]
fn verify_compares_run_by_run_unless_a_gap_is_drawn() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let base = "[study]\nname = \"v\"\nsamples = 3\ncontrollers = [\"adrc_predictor\"]\n[sim]\nduration = 0.2\nwindow = 0.1\n[plant]\ndelay = 0.02\n[random]\n";
    for (alpha, by_run, extra) in [
        ("{ dist = \"uniform\", min = 0.0, max = 0.0 }", true, ""),
        ("{ dist = \"uniform\", min = 0.0, max = 0.004 }", false, ""),
        // No gap, but the encoder quantizes.
        (
            "{ dist = \"uniform\", min = 0.0, max = 0.0 }",
            false,
            "counts = 16384\n",
        ),
    ] {
        let p = crate::common::write(
            dir.path(),
            "v.toml",
            &format!(
                "{}\"plant.alpha\" = {alpha}\n",
                base.replace("delay = 0.02\n", &format!("delay = 0.02\n{extra}"))
            ),
        );
        let o = crate::common::run(&["verify", p.to_str().unwrap()]);
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{out}{}", crate::common::stderr(&o));
        assert!(out.contains("PASS"), "{out}");
        assert_eq!(out.contains("beyond rtol"), by_run, "alpha {alpha}:\n{out}");
        assert_eq!(out.contains("distributions compared"), !by_run, "{out}");
        assert_eq!(
            out.contains("with encoder quantization"),
            !extra.is_empty(),
            "{out}"
        );
    }
}

/// Why quantized runs are compared by distribution: below one count the controller sees
/// no change, so float32's rounding and the conditioning probe (which acts before the
/// quantizer) are hidden until they grow past a count. On the paper's sweep with 16 384
/// counts, single runs part beyond the tolerance while the probe flags almost none of
/// them; by distribution the engines agree.
#[test]
fn quantized_runs_are_compared_by_distribution_for_the_reason_above() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = mc_study::study::validate::load(
        &root.join("studies/paper_delay_sweep.toml"),
        &["plant.counts=16384".to_string()],
    )
    .unwrap();
    assert_eq!(verify::rounding_sensitive(&s), Some("encoder quantization"));
    let batch = Batch::all(&s).unwrap();
    let got = gpu().run(&batch, &|_| {}).unwrap();
    let want = mc_study::engine::cpu::run(&batch, 0, &|_| {}).unwrap();
    let probe =
        mc_study::engine::cpu::run(&Batch::all(&verify::probe_study(&s)).unwrap(), 0, &|_| {})
            .unwrap();
    let by_run = verify::compare(&got, &want, Some(&probe));
    let failing: usize = by_run.metrics.iter().map(|d| d.fails).max().unwrap();
    assert!(failing > 0, "run by run they should part:\n{by_run}");
    assert!(
        by_run.ill_conditioned < failing,
        "the probe should miss most of them:\n{by_run}"
    );
    let r = verify::compare_distributions(&got, &want);
    assert!(r.pass, "{r}");
}

/// The GPU against its float32 twin (`engine::step`, the shader's algorithm line by line
/// on the same packed inputs): every controller, both transmissions, a delay off the
/// sample grid, quantization, the constant input gain, the double integrator. Not bit for
/// bit: lavapipe fuses multiply-adds (Vulkan allows it), so single roundings differ and
/// the loop's gains spread them. Over 20 ms (200 plant steps) that stays below 5e-7
/// relative here (measured), against the 1e-3 or more a changed formula gives; the
/// tolerance is 3e-6. Longer runs must agree on every verdict.
#[test]
fn gpu_matches_its_float32_twin() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let g = gpu();
    let short = "[sim]\nduration = 0.02\nwindow = 0.02\n";
    let cases = [
        // Backlash, random gap, payload and gain; a delay of 23.7 samples.
        format!(
            "[study]\nname = \"tw1\"\nsamples = 4\n{short}[plant]\ndelay = 0.0237\n[random]\n\"plant.alpha\" = {{ dist = \"uniform\", min = 0.0, max = 0.004 }}\n\"plant.m2\" = {{ dist = \"uniform\", min = 0.45, max = 0.75 }}\n\"plant.ka\" = {{ dist = \"uniform\", min = 0.8, max = 1.2 }}\n"
        ),
        // Rigid arm, quantization, constant gain, offsets.
        format!(
            "[study]\nname = \"tw2\"\nsamples = 3\n{short}[plant]\ntransmission = \"rigid\"\ndelay = 0.05\ncounts = 40000\n[controller]\ninput_gain = \"constant\"\n[random]\n\"plant.q_offset\" = {{ dist = \"uniform\", min = -0.05, max = 0.05 }}\n"
        ),
        // The double integrator.
        format!(
            "[study]\nname = \"tw3\"\nsamples = 2\n{short}[plant]\nkind = \"double_integrator\"\ntransmission = \"rigid\"\ndelay = 0.012\n"
        ),
    ];
    let mut worst: f64 = 0.0;
    for text in &cases {
        let s = study(text);
        let batch = Batch::all(&s).unwrap();
        let got = g.run(&batch, &|_| {}).unwrap();
        let (_, want) = mc_study::engine::step::run(&batch);
        assert_eq!(got.len(), want.len());
        for (j, (a, b)) in got.iter().zip(&want).enumerate() {
            assert_eq!(a.diverged, b.diverged, "{text}: job {j}");
            for d in mc_study::model::metrics::METRICS.iter() {
                if let (Some(x), Some(y)) = (d.get(a), d.get(b)) {
                    worst = worst.max((x - y).abs() / y.abs().max(1e-30));
                    assert!(
                        (x - y).abs() <= 3e-6 * y.abs() + 1e-12,
                        "{text}: job {j}, {}: GPU {x} against twin {y}",
                        d.name
                    );
                }
            }
        }
    }
    eprintln!("GPU against its float32 twin over 20 ms: largest relative difference {worst:e}");
    // 1.5 s at 30 ms: conventional ADRC diverges, the predictors do not, on both.
    let s = study(
        "[study]\nname = \"tw4\"\nsamples = 2\ncontrollers = [\"adrc_predictor\", \"adrc\", \"pid_predictor\"]\n[sim]\nduration = 1.5\n[plant]\ndelay = 0.03\n",
    );
    let batch = Batch::all(&s).unwrap();
    let got = g.run(&batch, &|_| {}).unwrap();
    let (_, want) = mc_study::engine::step::run(&batch);
    let verdicts =
        |m: &[mc_study::model::Metrics]| m.iter().map(|m| m.diverged).collect::<Vec<_>>();
    assert_eq!(verdicts(&got), verdicts(&want));
    assert_eq!(verdicts(&want), [false, true, false, false, true, false]);
}

/// A GPU command without a desktop session (no XDG_RUNTIME_DIR, as in containers and CI)
/// prints nothing but its own output: Mesa's device-select layer, which would print
/// "error: XDG_RUNTIME_DIR is invalid or not set" at every adapter enumeration, is off.
#[test]
fn a_gpu_command_without_a_desktop_session_prints_no_stray_lines() {
    let o = crate::common::bin()
        .args(["sim", "studies/quickstart.toml", "--backend", "gpu"])
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .output()
        .unwrap();
    let err = crate::common::stderr(&o);
    assert!(o.status.success(), "{err}");
    // Its one line of its own names the adapter.
    assert!(
        err.lines().count() == 1 && err.starts_with("on "),
        "stray lines on stderr:\n{err}"
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.trim_start().starts_with('{'), "{out}");
}

/// `scripts/device_check.sh` end to end on lavapipe at its small sizes: every verify and
/// benchmark runs and it says PASS; and it refuses, with a message and before running
/// anything, a missing binary or one built from another shader than the tree's.
#[test]
fn the_device_check_runs_end_to_end_and_refuses_a_stale_binary() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = root.join("scripts/device_check.sh");
    let dir = tempfile::tempdir().unwrap();
    let check = |cwd: &std::path::Path, bin: &str| {
        std::process::Command::new("bash")
            .arg(&script)
            .current_dir(cwd)
            .env("ADAPTER", "llvmpipe")
            .env("QUICK", "1")
            .env("B", bin)
            .env("OUT", dir.path())
            .output()
            .unwrap()
    };
    let bin = env!("CARGO_BIN_EXE_mc-study");
    let o = check(root, bin);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(text.contains("PASS: every step"), "{text}");
    assert!(
        text.contains("adapter: llvmpipe") && text.contains("binary: "),
        "{text}"
    );
    assert_eq!(text.matches("\nPASS\n").count(), 5, "five verifies: {text}");
    assert!(
        text.contains("workgroups of 256") && text.contains("workgroups of 32"),
        "{text}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("device_check.txt")).unwrap(),
        text
    );
    // A missing binary.
    let o = check(root, "/nonexistent/mc-study");
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(text.contains("FAIL: no binary"), "{text}");
    // A binary built from another shader than the tree's.
    let tree = tempfile::tempdir().unwrap();
    std::fs::create_dir(tree.path().join("shaders")).unwrap();
    let shader = std::fs::read_to_string(root.join("shaders/step.wgsl")).unwrap();
    std::fs::write(
        tree.path().join("shaders/step.wgsl"),
        shader + "// edited\n",
    )
    .unwrap();
    let o = check(tree.path(), bin);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(
        text.contains("built from another shaders/step.wgsl"),
        "{text}"
    );
    assert!(!text.contains("+ "), "nothing ran: {text}");
}

/// The host uploads no state: the shader forms each instance's initial state at sample 0,
/// and it is exactly `gpu::pack`'s (which the float32 twin starts from), bit for bit, for
/// every controller, both transmissions, offsets, quantization and the constant gain.
#[test]
fn the_shader_forms_packs_initial_state_bit_for_bit() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut g = gpu();
    for text in [
        "[study]\nname = \"i1\"\nsamples = 3\n[plant]\ndelay = 0.0237\n[random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.004 }\n\"plant.q_offset\" = { dist = \"uniform\", min = -0.05, max = 0.05 }\n",
        "[study]\nname = \"i2\"\nsamples = 2\n[plant]\ntransmission = \"rigid\"\ncounts = 40000\n[controller]\ninput_gain = \"constant\"\n[random]\n\"plant.q_offset\" = { dist = \"uniform\", min = -0.05, max = 0.05 }\n",
    ] {
        let s = study(text);
        let batch = Batch::all(&s).unwrap();
        let got = g.initial_states(&batch).unwrap();
        let t = &batch.table;
        let want: Vec<_> = batch
            .specs
            .iter()
            .map(|spec| {
                mc_study::engine::gpu::pack(
                    spec,
                    &batch.sim,
                    [t.q[0].x, t.q[0].y],
                    [t.qd[0].x, t.qd[0].y],
                )
                .1
            })
            .collect();
        assert_eq!(got.len(), want.len());
        for (j, (a, b)) in got.iter().zip(&want).enumerate() {
            assert_eq!(
                bytemuck::bytes_of(a),
                bytemuck::bytes_of(b),
                "{text}: job {j}: {a:?} against {b:?}"
            );
        }
    }
}

/// `search` and `rare` on the GPU engine: the worst run the search found, replayed by its
/// command (which names the GPU engine), gives the same float32 metrics; `rare` finishes and
/// a resume on another engine is refused.
#[test]
fn search_and_rare_run_on_the_gpu_engine_and_replay_there() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let _ = gpu();
    let dir = tempfile::tempdir().unwrap();
    let p = crate::common::write(
        dir.path(),
        "s.toml",
        "[study]\nname = \"s\"\ncontrollers = [\"adrc\"]\n[sim]\nduration = 0.5\nwindow = 0.25\n[random]\n\"plant.delay\" = { dist = \"uniform\", min = 0.0, max = 0.06 }\n\"plant.ka\" = { dist = \"uniform\", min = 0.8, max = 1.2 }\n[search]\npopulation = 8\ngenerations = 2\n[rare]\nruns = 100\nmax_levels = 1\nrepetitions = 3\n",
    );
    let out = dir.path().join("s.search");
    let o = crate::common::run(&[
        "search",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "gpu",
    ]);
    assert!(o.status.success(), "{}", crate::common::stderr(&o));
    let mut rd = csv::Reader::from_path(out.join("worst.csv")).unwrap();
    let h = rd.headers().unwrap().clone();
    let row = rd.records().next().unwrap().unwrap();
    let get = |k: &str| {
        row.get(h.iter().position(|x| x == k).unwrap())
            .unwrap()
            .to_string()
    };
    let replay = get("replay");
    assert!(replay.contains(" --backend gpu "), "{replay}");
    crate::common::assert_replay(&replay, get);
    let rare = dir.path().join("s.rare");
    let o = crate::common::run(&[
        "rare",
        p.to_str().unwrap(),
        "--out",
        rare.to_str().unwrap(),
        "--backend",
        "gpu",
    ]);
    assert!(o.status.success(), "{}", crate::common::stderr(&o));
    assert!(
        std::fs::read_to_string(rare.join("rare.md"))
            .unwrap()
            .contains("the GPU engine on ")
    );
}

/// `margin` on the GPU engine gives the CPU engine's margins within float32's reach: every
/// instance's bracket ends the same way, and its tolerated value within two tolerances of
/// the CPU's (a float32 run next to the boundary may pass where the float64 one fails, which
/// moves that bisection by a step).
#[test]
fn margin_on_the_gpu_engine_agrees_with_the_cpu_engine() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let _ = gpu();
    let dir = tempfile::tempdir().unwrap();
    let p = crate::common::write(
        dir.path(),
        "m.toml",
        "[study]\nname = \"m\"\nsamples = 4\ncontrollers = [\"adrc_predictor\", \"pid_predictor\"]\n[sim]\nduration = 1.0\n[plant]\ndelay = 0.05\n[controller]\nassumed_delay = 0.05\n[random]\n\"plant.ka\" = { dist = \"uniform\", min = 0.9, max = 1.1 }\n[margin]\nkey = \"plant.delay\"\nmax = 0.1\nscan = 10\ntolerance = 0.0005\n",
    );
    let mut tables = Vec::new();
    for backend in ["cpu", "gpu"] {
        let out = dir.path().join(backend);
        let o = crate::common::run(&[
            "margin",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            backend,
        ]);
        assert!(o.status.success(), "{}", crate::common::stderr(&o));
        let mut rd = csv::Reader::from_path(out.join("margins.csv")).unwrap();
        let h = rd.headers().unwrap().clone();
        let col = |k: &str| h.iter().position(|x| x == k).unwrap();
        let (oc, tc) = (col("outcome"), col("tolerated"));
        let t: Vec<(String, String)> = rd
            .records()
            .map(|r| {
                let r = r.unwrap();
                (r[oc].to_string(), r[tc].to_string())
            })
            .collect();
        tables.push(t);
    }
    assert_eq!(tables[0].len(), 8);
    for (c, g) in tables[0].iter().zip(&tables[1]) {
        assert_eq!(c.0, g.0, "outcomes differ");
        if c.0 == "margin" {
            let (a, b): (f64, f64) = (c.1.parse().unwrap(), g.1.parse().unwrap());
            assert!((a - b).abs() <= 2.0 * 0.0005 + 1e-12, "cpu {a}, gpu {b}");
        }
    }
}
