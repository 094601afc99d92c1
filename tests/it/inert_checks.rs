//! Every claim of `study::inert` checked both ways on the engine itself: for each plant
//! setting, controller and sweepable key, changing the key leaves the run bit for bit the
//! same exactly when the key is declared not to act, and changes it otherwise.

use mc_study::model::{ControllerKind, simulate};
use mc_study::study::params::{DEFS, P, ParamDef};

use crate::common::study;

/// A value that must change the run if the key acts at all: the default scaled by 1.5,
/// or, where that is no test (a zero default, or a torque limit the run never reaches),
/// a value that engages the feature.
fn perturbed(d: &ParamDef) -> f64 {
    match d.slot {
        P::ALPHA1 => 0.002,
        P::SIGMA_MEAS => 1e-3,
        P::COUNTS => 4096.0,
        P::QOFF1 => 0.05,
        P::UMAX1 => 0.3,
        _ => {
            assert!(d.default != 0.0, "{}: no perturbation chosen", d.key);
            1.5 * d.default
        }
    }
}

#[test]
fn keys_declared_inert_change_nothing_and_the_others_change_the_run() {
    let plants = [
        ("transmission = \"backlash\"\nalpha = 0.001\n", true, false),
        ("transmission = \"rigid\"\n", false, false),
        ("kind = \"double_integrator\"\n", false, true),
    ];
    let mut checked = 0;
    for (plant, backlash, di) in plants {
        let s = study(&format!(
            "[study]\nname = \"t\"\n[sim]\nduration = 0.6\nwindow = 0.3\n\
             [plant]\ndelay = 0.02\n{plant}[controller]\nassumed_delay = 0.03\n"
        ));
        assert_eq!((s.backlash, s.double_integrator), (backlash, di));
        let table = s.reference_table::<f64>().unwrap();
        let sim = s.sim_config();
        let run = |p: &mc_study::study::Params, c| {
            format!(
                "{:?}",
                simulate::<f64>(&s.spec_from(p, 0, c), &sim, &table, None)
            )
        };
        for c in ControllerKind::ALL {
            let base = run(&s.nominal, c);
            for d in DEFS.iter().filter(|d| d.sweepable) {
                let mut p = s.nominal.clone();
                p.set_def(d, None, perturbed(d));
                let same = run(&p, c) == base;
                let why = s.inert(d, c);
                assert_eq!(
                    same,
                    why.is_some(),
                    "{plant:?}, {}, {} = {}: declared {:?}, but the run {}",
                    c.name(),
                    d.key,
                    perturbed(d),
                    why,
                    if same { "did not change" } else { "changed" }
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 150, "{checked} checks");
}

#[test]
fn notes_name_the_axis_the_controllers_and_the_reason() {
    let s = study(
        "[study]\nname = \"t\"\ncontrollers = [\"adrc_predictor\", \"pid_predictor\", \"adrc\"]\n\
         [plant]\ntransmission = \"rigid\"\n\
         [sweep]\n\"controller.observer.omega_n\" = [20.0, 35.0]\n\"plant.delay\" = [0.01, 0.02, 0.03]\n\
         [random]\n\"plant.alpha\" = { dist = \"uniform\", min = 0.0, max = 0.01 }\n\
         \"controller.pid.kp\" = { dist = \"uniform\", min = 800.0, max = 900.0 }\n",
    );
    let notes = s.inert_notes();
    assert_eq!(notes.len(), 3, "{notes:#?}");
    assert!(
        notes[0].starts_with("controller.observer.omega_n (swept) does not act on pid_predictor:")
    );
    assert!(
        notes[0].contains("its 2 values repeat the same pid_predictor runs"),
        "{}",
        notes[0]
    );
    assert!(
        notes[1].starts_with("plant.alpha (random) does not act on any of the study's controllers")
    );
    assert!(notes[1].contains("rigid"), "{}", notes[1]);
    assert!(
        notes[2].starts_with("controller.pid.kp (random) does not act on adrc_predictor or adrc:")
    );
    // plant.delay acts on all three: no note.
    assert!(!notes.iter().any(|n| n.starts_with("plant.delay")));
}
