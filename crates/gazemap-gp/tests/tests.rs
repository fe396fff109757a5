//! Integration tests of gazemap-gp: one test binary, one module per concern.

mod util;

mod bad_input;
mod coregional;
mod gradients;
mod heteroscedastic;
mod observer;
mod reference;
mod serialization;
mod sparse;
mod warm;
