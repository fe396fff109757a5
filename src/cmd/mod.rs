//! One module per subcommand: each turns parsed arguments into calls to the library crates.

pub mod args;
pub mod attend;
pub mod attend_eval;
pub mod batch;
pub mod calibrate;
pub mod demo_maps;
pub mod formats;
pub mod gpr;
pub mod import;
pub mod predict;
pub mod render;
pub mod simulate;
pub mod study;
pub mod video;
pub mod vision;
