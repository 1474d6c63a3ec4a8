//! Leader → follower joint mapping.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite, check_len};

/// How one follower joint follows one leader joint: q_f = sign · q_l + offset, then clamped to
/// [lower, upper].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointMap {
    /// +1 or −1.
    pub sign: f64,
    /// Offset added after the sign, in the follower's units.
    pub offset: f64,
    /// Follower lower limit.
    pub lower: f64,
    /// Follower upper limit.
    pub upper: f64,
}

impl JointMap {
    /// The identity map within `[lower, upper]`.
    pub fn identity(lower: f64, upper: f64) -> Self {
        JointMap {
            sign: 1.0,
            offset: 0.0,
            lower,
            upper,
        }
    }

    /// Maps one leader value, returning the follower value and whether it was clamped.
    pub fn apply(&self, leader: f64) -> (f64, bool) {
        let raw = self.sign * leader + self.offset;
        let q = raw.clamp(self.lower, self.upper);
        (q, q != raw)
    }
}

/// A per-joint leader → follower map for one device (names in follower order).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeaderFollowerMap {
    /// Follower joint names.
    pub joints: Vec<String>,
    /// One map per joint.
    pub maps: Vec<JointMap>,
}

impl LeaderFollowerMap {
    /// Checks lengths, signs (±1) and limits (finite or infinite, lower ≤ upper).
    pub fn validate(&self) -> Result<()> {
        if self.joints.len() != self.maps.len() {
            return Err(Error::Config(format!(
                "leader→follower map: {} joint names for {} maps",
                self.joints.len(),
                self.maps.len()
            )));
        }
        for (name, m) in self.joints.iter().zip(&self.maps) {
            if m.sign != 1.0 && m.sign != -1.0 {
                return Err(Error::Config(format!(
                    "leader→follower map, joint '{name}': sign must be +1 or −1 (got {})",
                    m.sign
                )));
            }
            if !m.offset.is_finite() || m.lower.is_nan() || m.upper.is_nan() || m.lower > m.upper {
                return Err(Error::Config(format!(
                    "leader→follower map, joint '{name}': invalid offset or limits (offset {}, [{}, {}])",
                    m.offset, m.lower, m.upper
                )));
            }
        }
        Ok(())
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.maps.len()
    }

    /// True when the map has no joints.
    pub fn is_empty(&self) -> bool {
        self.maps.is_empty()
    }

    /// Maps a leader configuration into `follower`; returns how many joints were clamped.
    /// A non-finite leader value is an error and writes nothing.
    pub fn apply(&self, leader: &[f64], follower: &mut [f64]) -> Result<usize> {
        check_len("leader joint positions", leader, self.maps.len())?;
        check_len("follower command buffer", follower, self.maps.len())?;
        check_finite("leader joint positions", leader)?;
        let mut clamped = 0;
        for ((f, &l), m) in follower.iter_mut().zip(leader).zip(&self.maps) {
            let (v, c) = m.apply(l);
            *f = v;
            clamped += usize::from(c);
        }
        Ok(clamped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_signs_offsets_and_clamps() {
        let map = LeaderFollowerMap {
            joints: vec!["a".into(), "b".into()],
            maps: vec![
                JointMap {
                    sign: -1.0,
                    offset: 0.5,
                    lower: -1.0,
                    upper: 1.0,
                },
                JointMap::identity(-0.2, 0.2),
            ],
        };
        map.validate().unwrap();
        let mut out = [0.0; 2];
        assert_eq!(map.apply(&[0.25, 0.1], &mut out).unwrap(), 0);
        assert_eq!(out, [0.25, 0.1]);
        assert_eq!(map.apply(&[-1.0, 0.3], &mut out).unwrap(), 2);
        assert_eq!(out, [1.0, 0.2]);
        assert!(map.apply(&[f64::NAN, 0.0], &mut out).is_err());
        let mut bad = map.clone();
        bad.maps[0].sign = 2.0;
        assert!(bad.validate().unwrap_err().to_string().contains("'a'"));
    }
}
