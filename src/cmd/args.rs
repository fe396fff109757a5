//! Argument types shared by several subcommands, each with its one conversion to the library's
//! type (`From`), so that a value's meaning is written once.

use clap::ValueEnum;
use gazemap_formats::Phase;
use gazemap_study::region::RegionKind;

/// A study phase on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PhaseArg {
    /// Phase 1, the car is parked.
    Parked,
    /// Phase 2, driving.
    Driving,
}

impl From<PhaseArg> for Phase {
    fn from(p: PhaseArg) -> Self {
        match p {
            PhaseArg::Parked => Phase::Parked,
            PhaseArg::Driving => Phase::Driving,
        }
    }
}

/// A confidence region's definition on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RegionArg {
    /// The joint 2-D ellipse with the χ² (2 dof) radius.
    Ellipse,
    /// The rectangle of the per-axis central intervals.
    PerAxis,
}

impl From<RegionArg> for RegionKind {
    fn from(r: RegionArg) -> Self {
        match r {
            RegionArg::Ellipse => RegionKind::Ellipse,
            RegionArg::PerAxis => RegionKind::PerAxis,
        }
    }
}

impl RegionArg {
    /// The library's region kind.
    pub fn kind(self) -> RegionKind {
        RegionKind::from(self)
    }
}

/// How many problems of one input a command reports one by one before it only counts them
/// (`--max-errors` of `formats check` and `import`).
pub const DEFAULT_MAX_ERRORS: usize = 20;

/// The flag value of a library value: the one variant of `A` that converts to `value`, or
/// `None` when the library has a value no flag names (an enum that grew). How a flag's default
/// is read from the library's `Default` instead of being restated.
pub fn flag_of<A, L>(value: L) -> Option<A>
where
    A: ValueEnum + Copy,
    L: From<A> + PartialEq,
{
    A::value_variants()
        .iter()
        .copied()
        .find(|&a| L::from(a) == value)
}
