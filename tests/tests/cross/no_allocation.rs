//! A counting global allocator shows that law steps and plant steps allocate nothing.

use controller_proc::Controller;
use nalgebra::Vector2;
use plant_proc::{Plant, PlantModel};
use tsm_model::scenario::Scenario;
use tsm_tests::scenario;

use tsm_tests::count_allocations as count;

fn steps(s: &Scenario, ticks: u64) -> usize {
    let mut plant = Plant::<2>::from_scenario(s);
    let mut controller = Controller::<2>::from_scenario(s);
    let mut reference = tsm_model::reference::ReferenceGenerator::<2>::new(s.reference_model(), s.dt);
    let mut x = plant.initial_state();
    count(|| {
        for k in 0..ticks {
            if k == ticks / 2 {
                controller.switch_to(controller.active().other());
            }
            let r = reference.at(k);
            let out = controller.step(k, &x.q, &x.qd, &r);
            x = plant.step(&x, &out.u);
        }
        std::hint::black_box(x);
    })
}

#[test]
fn law_and_plant_steps_allocate_nothing() {
    for name in ["thesis/fig3_11", "thesis/fig4_44", "standard/fig3_26", "standard/fig4_32", "default"] {
        let s = scenario(name);
        assert_eq!(steps(&s, 2000), 0, "{name}");
    }
}

#[test]
fn a_single_plant_step_allocates_nothing() {
    // The counter sees allocations.
    assert_eq!(
        count(|| {
            std::hint::black_box(vec![1_u8]);
        }),
        1
    );
    let mut s = Scenario::default();
    for model in [tsm_model::scenario::PlantModelKind::ThesisAppendix, tsm_model::scenario::PlantModelKind::Planar2Link]
    {
        s.plant.model = model;
        let mut plant = Plant::<2>::from_scenario(&s);
        let x = plant.initial_state();
        assert_eq!(
            count(|| {
                std::hint::black_box(plant.step(&x, &Vector2::new(1.0, -1.0)));
            }),
            0
        );
    }
}

/// The in-process run allocates its trace up front: the count does not grow with the ticks.
#[test]
fn simulate_allocations_do_not_grow_with_ticks() {
    let mut short = scenario("thesis/fig3_26");
    short.ticks = Some(100);
    let mut long = short.clone();
    long.ticks = Some(800);
    let a = count(|| {
        std::hint::black_box(supervisor::simulate::run::<2>(&short));
    });
    let b = count(|| {
        std::hint::black_box(supervisor::simulate::run::<2>(&long));
    });
    assert_eq!(a, b, "allocations: {a} for 100 ticks, {b} for 800");
}

/// The plant and controller nodes with a jittered, lossy `[link]` (its in-flight queue is
/// preallocated): no allocation per tick.
#[test]
fn node_ticks_through_a_link_allocate_nothing() {
    for (name, set) in [
        ("thesis/fig3_26", ["link.delay_us=30000", "link.jitter_us=25000", "link.jitter=exponential", "link.loss=0.1"]),
        ("standard/fig4_44", ["link.delay_us=2500", "link.jitter_us=800", "link.jitter=normal", "link.loss=0.05"]),
    ] {
        let path = tsm_tests::root().join("scenarios").join(format!("{name}.toml"));
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        let s = Scenario::load(&path, &set).unwrap();
        let mut plant = plant_proc::PlantNode::<2>::new(&s).unwrap();
        let mut controller = controller_proc::ControllerNode::<2>::new(&s, false, None).unwrap();
        let n = 600;
        let allocations = count(|| {
            for k in 0..n {
                let state = plant.begin(k, 0, 0, false);
                if let controller_proc::Answer::Send { torque, .. } = controller.answer(&state, 0, || 0) {
                    plant.offer(&torque, 0);
                }
                std::hint::black_box(plant.finish(false));
            }
        });
        assert_eq!(allocations, 0, "{name}");
        assert!(plant.link().unwrap().lost() > 0, "{name}");
    }
}

/// The same through a state link (`path = "state"`, `"both"`): the plant node's state queue is
/// preallocated too; the controller answers each state as it is delivered.
#[test]
fn node_ticks_through_a_state_link_allocate_nothing() {
    for (name, path) in [("thesis/fig3_26", "state"), ("standard/fig4_44", "both")] {
        let set = [
            "link.delay_us=2500".to_string(),
            "link.jitter_us=800".into(),
            "link.jitter=normal".into(),
            "link.loss=0.05".into(),
            format!("link.path={path}"),
        ];
        let path_file = tsm_tests::root().join("scenarios").join(format!("{name}.toml"));
        let s = Scenario::load(&path_file, &set).unwrap();
        let mut plant = plant_proc::PlantNode::<2>::new(&s).unwrap();
        let mut controller = controller_proc::ControllerNode::<2>::new(&s, false, None).unwrap();
        assert!(plant.emulates_state_link(), "{name}");
        let mut answered = 0;
        let allocations = count(|| {
            for k in 0..600 {
                plant.begin(k, 0, 0, false);
                while let Some(state) = plant.next_delivery() {
                    if let controller_proc::Answer::Send { torque, .. } = controller.answer(&state, 0, || 0) {
                        plant.offer(&torque, 0);
                        answered += 1;
                    }
                }
                std::hint::black_box(plant.finish(false));
            }
        });
        assert_eq!(allocations, 0, "{name} {path}");
        assert!(answered > 400, "{name} {path}: {answered} states answered");
    }
}
