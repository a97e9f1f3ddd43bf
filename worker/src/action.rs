//! How a program's outputs become an environment action (the rules in `docs/bytecode.md`).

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
