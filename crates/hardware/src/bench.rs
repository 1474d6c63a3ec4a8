//! A hand alone in front of one object: the devices of a contact experiment (the paper's Q5
//! runs one grasp policy on several objects and compares the postures it ends in).
//!
//! A [`GraspBench`] places a named object in front of a fresh hand and hands out that hand; the
//! caller closes it through the [`DexterousHand`] trait (each command advances the bench by one
//! control period, as on a robot) and asks the bench how hard the hand presses on the object.
//!
//! ```
//! use nestdex_hardware::bench::{GraspBench, Placement};
//! use nestdex_hardware::stub::LagServo;
//! use nestdex_hardware::DexterousHand;
//!
//! /// A bench without objects: a lagging two-joint hand, no contact.
//! struct Empty;
//! impl GraspBench for Empty {
//!     type Hand = LagServo;
//!     type Error = std::convert::Infallible;
//!     fn objects(&self) -> Vec<String> {
//!         vec!["nothing".into()]
//!     }
//!     fn demonstration_placement(&self, seed: u64) -> Placement {
//!         Placement { seed, jitter_m: 0.01, size_variation: 0.05 }
//!     }
//!     fn place(&mut self, _object: &str, _at: &Placement) -> Result<LagServo, Self::Error> {
//!         Ok(LagServo::new("hand", vec![0.0; 2], vec![(0.0, 1.0); 2], 0.5))
//!     }
//!     fn normal_force(&self, _hand: &LagServo) -> f64 {
//!         0.0
//!     }
//! }
//!
//! let mut bench = Empty;
//! let mut hand = bench.place("nothing", &Placement::nominal(3)).unwrap();
//! hand.command(&[1.0, 1.0]).unwrap();
//! assert_eq!(bench.normal_force(&hand), 0.0);
//! ```

use crate::DexterousHand;

/// Where and how an object is placed: nominal (no variation) or drawn from `seed` within the
/// given ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Seed of the draw (and of the bench's read-out noise).
    pub seed: u64,
    /// Placement jitter (± m along each horizontal axis).
    pub jitter_m: f64,
    /// Object size variation (± relative).
    pub size_variation: f64,
}

impl Placement {
    /// The object at its nominal place and size.
    pub fn nominal(seed: u64) -> Self {
        Placement {
            seed,
            jitter_m: 0.0,
            size_variation: 0.0,
        }
    }
}

/// A hand and one object at a time (see the module documentation).
pub trait GraspBench {
    /// The hand it hands out.
    type Hand: DexterousHand;
    /// Why an object could not be placed (an unknown name, a placement out of reach).
    type Error: std::error::Error + Send + Sync + 'static;

    /// The objects it can place, by name.
    fn objects(&self) -> Vec<String>;
    /// The placement ranges the hand-skill demonstrations were recorded with, drawn from `seed`
    /// (what a policy trained on them has seen).
    fn demonstration_placement(&self, seed: u64) -> Placement;
    /// A fresh hand, open, with `object` placed in front of it.
    fn place(&mut self, object: &str, at: &Placement) -> Result<Self::Hand, Self::Error>;
    /// The normal force (N) the hand exerts on the placed object, as of its last command.
    fn normal_force(&self, hand: &Self::Hand) -> f64;
}

impl<B: GraspBench + ?Sized> GraspBench for &mut B {
    type Hand = B::Hand;
    type Error = B::Error;
    fn objects(&self) -> Vec<String> {
        (**self).objects()
    }
    fn demonstration_placement(&self, seed: u64) -> Placement {
        (**self).demonstration_placement(seed)
    }
    fn place(&mut self, object: &str, at: &Placement) -> Result<Self::Hand, Self::Error> {
        (**self).place(object, at)
    }
    fn normal_force(&self, hand: &Self::Hand) -> f64 {
        (**self).normal_force(hand)
    }
}

impl<B: GraspBench + ?Sized> GraspBench for Box<B> {
    type Hand = B::Hand;
    type Error = B::Error;
    fn objects(&self) -> Vec<String> {
        (**self).objects()
    }
    fn demonstration_placement(&self, seed: u64) -> Placement {
        (**self).demonstration_placement(seed)
    }
    fn place(&mut self, object: &str, at: &Placement) -> Result<Self::Hand, Self::Error> {
        (**self).place(object, at)
    }
    fn normal_force(&self, hand: &Self::Hand) -> f64 {
        (**self).normal_force(hand)
    }
}
