//! The end-to-end tests: one binary (one link on CI), each file a module.

mod acceptance;
mod budget;
mod deploy;
mod distributed;
mod eval;
mod export;
mod faults;
mod golden;
mod hardening;
mod hostile;
mod layers;
mod map_elites;
mod netns;
mod pipelined;
mod py_worker;
mod security;
mod tensorboard;
mod train;
mod tuning;
mod web;
mod wire;
