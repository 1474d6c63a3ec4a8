//! The description of one inner hand skill.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite};

/// Everything the copilot needs to know about one inner hand skill besides its policy weights.
///
/// `start_posture` is the per-joint mean of the first recorded joint positions over the skill's
/// demonstrations ([`SkillSpec::start_posture_from_demos`]); `t_max` is the length of its longest
/// demonstration (Eq. 5, [`SkillSpec::t_max_from_lengths`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkillSpec {
    /// Short name ("grasp").
    pub name: String,
    /// The text a skill selector sees for this skill.
    pub description: String,
    /// Hand posture at execution index 0.
    pub start_posture: Vec<f64>,
    /// T_max: number of execution indices (indices run 0 … T_max − 1).
    pub t_max: usize,
    /// Proprioceptive history length h.
    pub history_len: usize,
    /// Inner chunk horizon H_in.
    pub chunk_horizon: usize,
    /// Hand joint names, in command order.
    pub joint_names: Vec<String>,
}

impl SkillSpec {
    /// Number of hand joints this skill commands.
    pub fn dof(&self) -> usize {
        self.start_posture.len()
    }

    /// Checks internal consistency; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            return Err(Error::Config("skill name is empty".into()));
        }
        if self.start_posture.is_empty() {
            return Err(Error::Config(format!(
                "skill '{}': start_posture is empty",
                self.name
            )));
        }
        check_finite(
            &format!("skill '{}' start_posture", self.name),
            &self.start_posture,
        )?;
        if self.t_max < 1 {
            return Err(Error::Config(format!(
                "skill '{}': t_max must be ≥ 1",
                self.name
            )));
        }
        if self.history_len < 1 || self.chunk_horizon < 1 {
            return Err(Error::Config(format!(
                "skill '{}': history_len and chunk_horizon must be ≥ 1 (got {} and {})",
                self.name, self.history_len, self.chunk_horizon
            )));
        }
        if !self.joint_names.is_empty() && self.joint_names.len() != self.start_posture.len() {
            return Err(Error::Config(format!(
                "skill '{}': {} joint names for a {}-joint start_posture",
                self.name,
                self.joint_names.len(),
                self.start_posture.len()
            )));
        }
        Ok(())
    }

    /// T_max = max_n T_n over the demonstration lengths (Eq. 5).
    pub fn t_max_from_lengths(lengths: &[usize]) -> Result<usize> {
        match lengths.iter().copied().max() {
            Some(t) if t > 0 => Ok(t),
            _ => Err(Error::Insufficient(
                "T_max needs at least one non-empty demonstration".into(),
            )),
        }
    }

    /// Per-joint mean of the first recorded joint positions of each demonstration.
    pub fn start_posture_from_demos(first_q: &[&[f64]]) -> Result<Vec<f64>> {
        let Some(first) = first_q.first() else {
            return Err(Error::Insufficient(
                "start posture needs at least one demonstration".into(),
            ));
        };
        let dof = first.len();
        let mut mean = vec![0.0; dof];
        for (n, q) in first_q.iter().enumerate() {
            if q.len() != dof {
                return Err(Error::Shape {
                    what: format!("first joint positions of demonstration {n}"),
                    expected: dof.to_string(),
                    got: q.len().to_string(),
                });
            }
            check_finite(&format!("first joint positions of demonstration {n}"), q)?;
            for (m, v) in mean.iter_mut().zip(q.iter()) {
                *m += v;
            }
        }
        let n = first_q.len() as f64;
        mean.iter_mut().for_each(|m| *m /= n);
        Ok(mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SkillSpec {
        SkillSpec {
            name: "grasp".into(),
            description: "close the hand around an object".into(),
            start_posture: vec![0.0, 0.1],
            t_max: 10,
            history_len: 3,
            chunk_horizon: 4,
            joint_names: vec!["a".into(), "b".into()],
        }
    }

    #[test]
    fn derived_quantities() {
        assert_eq!(
            SkillSpec::t_max_from_lengths(&[120, 340, 200]).unwrap(),
            340
        );
        assert!(SkillSpec::t_max_from_lengths(&[]).is_err());
        let p = SkillSpec::start_posture_from_demos(&[&[0.0, 1.0], &[0.5, 3.0]]).unwrap();
        assert_eq!(p, vec![0.25, 2.0]);
        assert!(SkillSpec::start_posture_from_demos(&[&[0.0, 1.0], &[0.5]]).is_err());
    }

    #[test]
    fn validation_names_the_field() {
        assert!(spec().validate().is_ok());
        let mut s = spec();
        s.joint_names.pop();
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("joint names")
        );
        let mut s = spec();
        s.t_max = 0;
        assert!(s.validate().unwrap_err().to_string().contains("t_max"));
        let mut s = spec();
        s.start_posture[1] = f64::NAN;
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("start_posture")
        );
    }

    #[test]
    fn serde_round_trip() {
        let s = spec();
        let j = serde_json::to_string(&s).unwrap();
        let back: SkillSpec = serde_json::from_str(&j).unwrap();
        assert_eq!(s, back);
    }
}
