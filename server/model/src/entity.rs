//! Entities of the vCEW framework: kinematics + body + radar signature + optional sensors.
//! Explorer has two (the attacking UCAV and the defending observation station), but nothing
//! here is specific to them, so more kinds, sensors and weapons can be added later.

use serde::{Deserialize, Serialize};

use super::geometry::Vec3;
use super::params::Cylinder;
use super::pdps::Track;

/// What an entity is, for display and for role-specific rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EntityKind {
    /// The unmanned combat air vehicle (the attacker).
    Ucav,
    /// The observation station (the defender).
    Station,
}

/// How an entity moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mobility {
    /// Never moves (speed 0).
    Static,
    /// Flies under the overload box and speed bound of Sec. III-B.
    Maneuvering,
}

/// Which way a body's cylinder axis points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AxisMode {
    /// Along the velocity (the UCAV); the last heading when the speed is 0.
    Velocity,
    /// Along the local vertical (the station).
    Vertical,
}

/// How an entity reflects radar energy (Eq. 9).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Signature {
    /// RCS 1 from every angle.
    Isotropic,
    /// Stealth coating: RCS ξ_min nose-on, rising linearly to 1 at the beam, 1 behind.
    Stealth {
        /// Nose-on RCS ξ_min.
        xi_min: f64,
    },
}

/// Position and motion of an entity in OXYZ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Kinematics {
    /// Position, km.
    pub position: Vec3,
    /// Velocity, km/s.
    pub velocity: Vec3,
    /// Unit direction of the last non-zero velocity (the heading kept when the speed is 0).
    pub heading: Vec3,
}

impl Kinematics {
    /// A body at rest at `position` whose heading is `heading` (unit).
    pub fn at_rest(position: Vec3, heading: Vec3) -> Kinematics {
        Kinematics {
            position,
            velocity: Vec3::zeros(),
            heading,
        }
    }

    /// A body moving with `velocity` (non-zero).
    pub fn moving(position: Vec3, velocity: Vec3) -> Kinematics {
        Kinematics {
            position,
            velocity,
            heading: velocity.normalize(),
        }
    }

    /// Unit direction of motion: the velocity's, or the last heading when the speed is 0.
    pub fn direction(&self) -> Vec3 {
        let n = self.velocity.norm();
        if n > 0.0 {
            self.velocity / n
        } else {
            self.heading
        }
    }
}

/// A search radar with its data-processing track on one target entity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Radar {
    /// Maximum detection range ρ_max against an RCS of 1, km.
    pub rho_max: f64,
    /// Index of the entity this radar tracks.
    pub target: usize,
    /// Whether the target was detected on the latest radar pass.
    pub detected: bool,
    /// The PDPS track, while one exists (Sec. III-E).
    pub track: Option<Track>,
    /// Steps of the episode on which the target was detected.
    pub detection_steps: u32,
}

impl Radar {
    /// A search radar that looks for entity `target`, with no track yet.
    pub fn new(rho_max: f64, target: usize) -> Radar {
        Radar {
            rho_max,
            target,
            detected: false,
            track: None,
            detection_steps: 0,
        }
    }
}

/// One entity of the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entity {
    /// What it is.
    pub kind: EntityKind,
    /// How it moves.
    pub mobility: Mobility,
    /// Where it is and how it moves.
    pub kinematics: Kinematics,
    /// Its cylindrical body.
    pub body: Cylinder,
    /// Which way the body's axis points.
    pub axis_mode: AxisMode,
    /// How radars see it.
    pub signature: Signature,
    /// Its search radar, if any.
    pub radar: Option<Radar>,
}

impl Entity {
    /// Unit axis of the body's cylinder.
    pub fn axis(&self) -> Vec3 {
        match self.axis_mode {
            AxisMode::Velocity => self.kinematics.direction(),
            AxisMode::Vertical => self.kinematics.position.normalize(),
        }
    }
}
