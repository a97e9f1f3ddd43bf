//! PLACEHOLDER (being written): MountainCarContinuous.
use super::*;
pub struct MountainCarContinuous;
impl MountainCarContinuous { pub fn new() -> Self { MountainCarContinuous } }
impl Env for MountainCarContinuous {
    fn spec(&self) -> &EnvSpec { todo!() }
    fn reset(&mut self, _seed: u64, _obs: &mut [f64]) { todo!() }
    fn step(&mut self, _action: Action<'_>, _obs: &mut [f64]) -> Step { todo!() }
    fn state(&self) -> Vec<f64> { todo!() }
    fn set_state(&mut self, _state: &[f64], _e: u32) -> Result<(), EnvError> { todo!() }
}
