//! The fixed sizes that every buffer of the real-time path is built for.
//!
//! The solver keeps per-mesh state in arrays, and telemetry's samples are
//! `#[repr(C)]` values of a fixed size (so that iceoryx2 can share them
//! without serialisation): both are sized from these constants, defined here
//! at the bottom so that the config's validation, the solver and telemetry
//! read the same numbers. [`check_sizes`] is the one check of a model against
//! them.

/// Most meshes (geared pairs with lash) the solver steps.
pub const MAX_MESHES: usize = 4;
/// Most friction clutches the solver steps.
pub const MAX_CLUTCHES: usize = 4;
/// Most torque converters the solver applies.
pub const MAX_CONVERTERS: usize = 1;
/// Gears of a gearbox.
pub const MAX_GEARS: usize = 10;
/// Most brakes (one per wheel) the solver applies.
pub const MAX_BRAKES: usize = 4;
/// Most coordinates (degrees of freedom) a telemetry sample carries.
pub const MAX_COORDS: usize = 16;
/// Most shafts a telemetry sample carries.
pub const MAX_SHAFTS: usize = 16;
/// Most internal steps per frame in step-level telemetry.
pub const MAX_STEPS_PER_FRAME: usize = 128;

/// A model or frame larger than a fixed-size buffer holds.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the model has {n} {what}; at most {max} are supported")]
pub struct TooLarge {
    /// What is counted (`coordinates`, `shafts`, `meshes`, `steps per frame`).
    pub what: &'static str,
    /// How many there are.
    pub n: usize,
    /// How many fit.
    pub max: usize,
}

/// Checks a model's sizes (and, for step-level telemetry, its steps per frame)
/// against the fixed buffers.
pub fn check_sizes(
    coordinates: usize,
    shafts: usize,
    meshes: usize,
    steps_per_frame: Option<usize>,
) -> Result<(), TooLarge> {
    let check = |what, n: usize, max: usize| {
        if n > max {
            Err(TooLarge { what, n, max })
        } else {
            Ok(())
        }
    };
    check("coordinates", coordinates, MAX_COORDS)?;
    check("shafts", shafts, MAX_SHAFTS)?;
    check("meshes", meshes, MAX_MESHES)?;
    if let Some(steps) = steps_per_frame {
        check("steps per frame", steps, MAX_STEPS_PER_FRAME)?;
    }
    Ok(())
}
