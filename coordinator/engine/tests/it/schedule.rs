//! The piecewise-constant budget schedule.

use gprl_engine::eval::schedule::{Schedule, ScheduleError};

#[test]
fn classic_control_pieces() {
    let s = Schedule::classic_control();
    for (g, t) in [
        (0, 5),
        (49, 5),
        (50, 10),
        (99, 10),
        (100, 20),
        (189, 20),
        (190, 50),
        (200, 50),
        (10_000, 50),
    ] {
        assert_eq!(s.budget(g), t, "generation {g}");
    }
    let m = Schedule::mountain_car_continuous();
    assert_eq!(
        (m.budget(24), m.budget(25), m.budget(89), m.budget(90)),
        (25, 50, 100, 250)
    );
    let j = Schedule::mujoco_box2d();
    assert_eq!(
        (j.budget(999), j.budget(1000), j.budget(1949), j.budget(1950)),
        (25, 50, 100, 250)
    );
}

#[test]
fn total_episodes_of_the_classic_preset() {
    // Gen 0: 100 + 5·16; gens 1–49: 49·180; 50–99: 50·260; 100–189: 90·420; 190–200: 11·900.
    let s = Schedule::classic_control();
    assert_eq!(
        s.total_episodes(200, 100, 100, 16),
        180 + 8_820 + 13_000 + 37_800 + 9_900
    );
    // k larger than the population is clamped to it.
    assert_eq!(Schedule::new(&[], 2).total_episodes(0, 3, 3, 16), 3 + 2 * 3);
}

#[test]
fn unordered_pieces_are_rejected() {
    assert_eq!(Schedule::classic_control().validate(), Ok(()));
    let bad = Schedule::new(&[(50, 5), (50, 10)], 20);
    assert_eq!(
        bad.validate(),
        Err(ScheduleError::NotIncreasing {
            index: 1,
            until: 50,
            previous: 50
        })
    );
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("schedule.steps[1].until")
    );
}
