//! How a program's outputs become an environment action (the rules in `docs/bytecode.md`, checked case by case
//! against the shared vectors `proto/testdata/action_vectors.json` by `tests/action_vectors.rs`).

use crate::bytecode::ActionKind;
use crate::envs::{Action, ActionSpace};

/// Maps program outputs to an action. `scratch` receives float32 values for box spaces.
///
/// Continuous outputs are cast to float32 (NaN becomes 0.0, ±inf saturates) and clipped to the bounds here,
/// so the environment receives what gymnasium's clipping would give. Discrete-2 takes action 1 when the
/// single output is > 0. Discrete-n takes the first largest output; NaN never wins, and all-NaN gives 0.
pub fn map_action<'a>(kind: ActionKind, outputs: &[f64], space: &ActionSpace, scratch: &'a mut Vec<f32>) -> Action<'a> {
    match kind {
        ActionKind::Discrete2 => Action::Discrete(u32::from(outputs[0] > 0.0)),
        ActionKind::DiscreteN => {
            let mut best = 0usize;
            let mut best_value = f64::NEG_INFINITY;
            for (i, &v) in outputs.iter().enumerate() {
                if v > best_value {
                    best = i;
                    best_value = v;
                }
            }
            Action::Discrete(best as u32)
        }
        ActionKind::Continuous => {
            scratch.clear();
            match space {
                ActionSpace::Box { low, high, .. } => {
                    for (i, &v) in outputs.iter().enumerate() {
                        let v = if v.is_nan() { 0.0 } else { v as f32 };
                        scratch.push(v.clamp(low[i], high[i]));
                    }
                }
                ActionSpace::Discrete { .. } => scratch.extend(outputs.iter().map(|&v| v as f32)),
            }
            Action::Continuous(scratch)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(low: &[f32], high: &[f32]) -> ActionSpace {
        ActionSpace::Box {
            low: low.to_vec(),
            high: high.to_vec(),
            names: vec![String::new(); low.len()],
        }
    }

    fn discrete(n: u32) -> ActionSpace {
        ActionSpace::Discrete {
            n,
            names: vec![String::new(); n as usize],
        }
    }

    fn index(kind: ActionKind, outputs: &[f64]) -> u32 {
        let mut scratch = Vec::new();
        match map_action(kind, outputs, &discrete(outputs.len().max(2) as u32), &mut scratch) {
            Action::Discrete(a) => a,
            other => panic!("expected a discrete action, got {other:?}"),
        }
    }

    fn continuous(outputs: &[f64], space: &ActionSpace) -> Vec<f32> {
        let mut scratch = Vec::new();
        match map_action(ActionKind::Continuous, outputs, space, &mut scratch) {
            Action::Continuous(v) => v.to_vec(),
            other => panic!("expected a continuous action, got {other:?}"),
        }
    }

    #[test]
    fn discrete2_takes_one_only_for_positive_outputs() {
        assert_eq!(index(ActionKind::Discrete2, &[0.5]), 1);
        assert_eq!(index(ActionKind::Discrete2, &[f64::MIN_POSITIVE]), 1);
        assert_eq!(index(ActionKind::Discrete2, &[f64::INFINITY]), 1);
        assert_eq!(index(ActionKind::Discrete2, &[0.0]), 0);
        assert_eq!(index(ActionKind::Discrete2, &[-0.0]), 0);
        assert_eq!(index(ActionKind::Discrete2, &[-3.0]), 0);
        assert_eq!(index(ActionKind::Discrete2, &[f64::NAN]), 0);
    }

    #[test]
    fn discrete_n_takes_the_first_largest_and_nan_never_wins() {
        assert_eq!(index(ActionKind::DiscreteN, &[1.0, 3.0, 2.0]), 1);
        assert_eq!(index(ActionKind::DiscreteN, &[2.0, 5.0, 5.0]), 1);
        assert_eq!(index(ActionKind::DiscreteN, &[f64::NAN, -1.0, -2.0]), 1);
        assert_eq!(index(ActionKind::DiscreteN, &[0.0, f64::NAN, -1.0]), 0);
        assert_eq!(index(ActionKind::DiscreteN, &[-1.0, f64::NAN, f64::INFINITY]), 2);
        assert_eq!(index(ActionKind::DiscreteN, &[f64::NAN, f64::NAN, f64::NAN]), 0);
        assert_eq!(
            index(ActionKind::DiscreteN, &[f64::NEG_INFINITY, f64::NEG_INFINITY, 0.0]),
            2
        );
        // -0.0 and 0.0 compare equal, so the first of them wins.
        assert_eq!(index(ActionKind::DiscreteN, &[-0.0, 0.0]), 0);
    }

    #[test]
    fn continuous_casts_to_f32_maps_nan_to_zero_and_clips() {
        let space = boxed(&[-2.0, -1.0, -1.0, -1.0], &[2.0, 1.0, 1.0, 1.0]);
        let got = continuous(&[0.1, f64::NAN, 7.5, f64::NEG_INFINITY], &space);
        assert_eq!(got, vec![0.1f32, 0.0, 1.0, -1.0]);
        assert_eq!(got[0].to_bits(), (0.1f64 as f32).to_bits());
        // Beyond f32's range the cast saturates to infinity, which the bounds then clip.
        assert_eq!(continuous(&[1e300], &boxed(&[-3.0], &[3.0])), vec![3.0]);
        // NaN becomes 0, which is then clipped into bounds that exclude it.
        assert_eq!(continuous(&[f64::NAN], &boxed(&[0.5], &[1.0])), vec![0.5]);
    }

    #[test]
    fn scratch_is_reused_not_appended() {
        let space = boxed(&[-1.0], &[1.0]);
        let mut scratch = vec![9.0, 9.0, 9.0];
        let action = map_action(ActionKind::Continuous, &[0.25], &space, &mut scratch);
        assert_eq!(action, Action::Continuous(&[0.25]));
    }
}
