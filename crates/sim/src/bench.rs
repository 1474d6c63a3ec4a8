//! The simulator's grasp bench ([`nestdex_hardware::bench::GraspBench`]): the hand on its arm,
//! held at the grasp pose of one object of the grasp set ([`crate::scene::GraspScene`]), the
//! object resting on the table in front of it.
//!
//! ```
//! use nestdex_hardware::bench::{GraspBench, Placement};
//! use nestdex_hardware::DexterousHand;
//! use nestdex_sim::bench::SimGraspBench;
//! use nestdex_sim::scene::closing_command;
//!
//! let mut bench = SimGraspBench;
//! assert_eq!(bench.objects(), ["scallion", "bottle", "radish", "cup"]);
//! let mut hand = bench.place("bottle", &Placement::nominal(7)).unwrap();
//! for _ in 0..100 {
//!     hand.command(&closing_command(0.5)).unwrap();
//! }
//! assert!(bench.normal_force(&hand) > 1.0);
//! assert!(bench.place("teapot", &Placement::nominal(7)).is_err());
//! ```

use std::sync::{Arc, Mutex};

use nestdex_hardware::bench::{GraspBench, Placement};

use crate::demos::SkillDemoConfig;
use crate::devices::SimHand;
use crate::objects::ObjectKind;
use crate::scene::GraspScene;
use crate::world::WorldConfig;

/// The grasp bench (see the module documentation).
#[derive(Clone, Copy, Debug, Default)]
pub struct SimGraspBench;

/// An object the simulator does not have.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown object '{name}' (known: {known})")]
pub struct UnknownObject {
    /// The name asked for.
    pub name: String,
    /// The names there are, comma-separated.
    pub known: String,
}

impl GraspBench for SimGraspBench {
    type Hand = SimHand;
    type Error = UnknownObject;

    fn objects(&self) -> Vec<String> {
        ObjectKind::ALL
            .iter()
            .map(|k| k.name().to_string())
            .collect()
    }

    fn demonstration_placement(&self, seed: u64) -> Placement {
        let demos = SkillDemoConfig::grasp();
        Placement {
            seed,
            jitter_m: demos.jitter_m,
            size_variation: demos.size_variation,
        }
    }

    fn place(&mut self, object: &str, at: &Placement) -> Result<SimHand, UnknownObject> {
        let kind = ObjectKind::named(object).ok_or_else(|| UnknownObject {
            name: object.to_string(),
            known: self.objects().join(", "),
        })?;
        let scene = GraspScene::new(kind, at.seed, at.jitter_m, at.size_variation);
        let world = scene.world(WorldConfig::default(), at.seed);
        Ok(SimHand::new(Arc::new(Mutex::new(world)), 0))
    }

    fn normal_force(&self, hand: &SimHand) -> f64 {
        hand.world().lock().map_or(f64::NAN, |w| {
            w.objects().first().map_or(0.0, |o| o.normal_force)
        })
    }
}
