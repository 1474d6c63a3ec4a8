//! One recorded episode as a recording for the rerun viewer (<https://rerun.io>), behind the
//! `rerun` cargo feature (the rerun SDK is large; CI does not build it). `nestdex view … --rrd
//! FILE` calls [`export`].
//!
//! Timelines: `step` (the control step) and `time` (the episode's timestamps). Per pair k:
//! * `pair{k}/arm/links` and `pair{k}/hand/links`: link origins (points and the kinematic
//!   chain as line strips) from forward kinematics of the recorded joint positions with the
//!   built-in arm and hand, the hand mounted on the arm's flange at a [`HandMount`], in the
//!   arm's base frame — at 20 Hz;
//! * `pair{k}/camera`: the wrist frames, when recorded;
//! * `pair{k}/hand/{q,command,command_raw,effort}/{joint}` and `pair{k}/{clutch,exec}`:
//!   scalars every step;
//! * `events`: the episode's events as text.

use std::path::Path;

use nestdex_data::{DatasetDescription, Episode};

use crate::Result;

/// Where the hand's base sits in the arm's flange frame (the platform's mounting; the
/// simulator's is `nestdex_sim::world::palm_mount`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandMount {
    /// Rotation, row-major (hand frame → flange frame).
    pub rot: [[f64; 3]; 3],
    /// Offset of the hand's base in the flange frame (m).
    pub pos: [f64; 3],
}

/// Writes `ep` (described by `desc`) to `path` as a rerun recording, the hand drawn at `mount`
/// on the arm's flange; returns the number of steps written.
#[cfg(feature = "rerun")]
pub fn export(
    desc: &DatasetDescription,
    ep: &Episode,
    path: &Path,
    mount: &HandMount,
) -> Result<usize> {
    use crate::PlotError;
    use nestdex_kinematics::{FkState, robots};

    let rr = |e: &dyn std::fmt::Display| PlotError::Rerun {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let rec = rerun::RecordingStreamBuilder::new("nestdex")
        .save(path)
        .map_err(|e| rr(&e))?;
    let arm = robots::arm();
    let hand = robots::hand();
    let mut arm_fk = FkState::new(&arm);
    let mut hand_fk = FkState::new(&hand);
    // The built-in arm names its last link `flange`, where the simulator mounts the hand.
    let flange = arm
        .link("flange")
        .unwrap_or(arm.link_count().saturating_sub(1));
    let mount_rot = nalgebra::Matrix3::from_fn(|i, j| mount.rot[i][j]);
    let mount_pos = nalgebra::Vector3::new(mount.pos[0], mount.pos[1], mount.pos[2]);
    let chains = |tree: &nestdex_kinematics::KinematicTree| -> Vec<Vec<usize>> {
        // Each leaf's path to the root, as a strip of link indices.
        let n = tree.link_count();
        let parents: Vec<Option<usize>> = (0..n)
            .map(|l| tree.parent_joint(l).map(|j| tree.joints()[j].parent))
            .collect();
        (0..n)
            .filter(|l| !parents.contains(&Some(*l)))
            .map(|leaf| {
                let mut strip = vec![leaf];
                let mut at = leaf;
                while let Some(p) = parents[at] {
                    strip.push(p);
                    at = p;
                }
                strip
            })
            .collect()
    };
    let (arm_chains, hand_chains) = (chains(&arm), chains(&hand));
    for (t, &time) in ep.time.iter().enumerate() {
        rec.set_time_sequence("step", t as i64);
        rec.set_duration_secs("time", time);
        for (k, pair) in ep.pairs.iter().enumerate() {
            let base = format!("pair{k}");
            let names = desc
                .pairs
                .get(k)
                .map(|p| p.hand_joints.clone())
                .unwrap_or_default();
            let scalars = |what: &str, row: &[f64]| -> Result<()> {
                for (j, v) in row.iter().enumerate() {
                    let name = names.get(j).cloned().unwrap_or_else(|| format!("j{j}"));
                    rec.log(
                        format!("{base}/hand/{what}/{name}"),
                        &rerun::Scalars::single(*v),
                    )
                    .map_err(|e| rr(&e))?;
                }
                Ok(())
            };
            scalars("q", pair.hand_q.row(t))?;
            scalars("effort", pair.hand_effort.row(t))?;
            if let Some(c) = &pair.hand_command {
                scalars("command", c.row(t))?;
            }
            if let Some(c) = &pair.hand_command_raw {
                scalars("command_raw", c.row(t))?;
            }
            if let Some(c) = &pair.clutch {
                rec.log(format!("{base}/clutch"), &rerun::Scalars::single(c[t]))
                    .map_err(|e| rr(&e))?;
            }
            if let Some(x) = &pair.exec {
                rec.log(format!("{base}/exec"), &rerun::Scalars::single(x[t] as f64))
                    .map_err(|e| rr(&e))?;
            }
            if t % 5 == 0 {
                let hand_q = pair.hand_q.row(t);
                let mut pts_arm = Vec::new();
                let mut flange_pose = None;
                if let Some(aq) = &pair.arm_q
                    && aq.cols() == arm.dof()
                    && arm.forward(aq.row(t), &mut arm_fk).is_ok()
                {
                    pts_arm = (0..arm.link_count())
                        .map(|l| {
                            let p = arm_fk.position(l);
                            [p.x as f32, p.y as f32, p.z as f32]
                        })
                        .collect();
                    flange_pose = Some((*arm_fk.rotation(flange), *arm_fk.position(flange)));
                }
                if !pts_arm.is_empty() {
                    let strips: Vec<Vec<[f32; 3]>> = arm_chains
                        .iter()
                        .map(|c| c.iter().map(|&l| pts_arm[l]).collect())
                        .collect();
                    rec.log(
                        format!("{base}/arm/links"),
                        &rerun::Points3D::new(pts_arm.clone()),
                    )
                    .map_err(|e| rr(&e))?;
                    rec.log(
                        format!("{base}/arm/chain"),
                        &rerun::LineStrips3D::new(strips),
                    )
                    .map_err(|e| rr(&e))?;
                }
                if hand_q.len() == hand.dof() && hand.forward(hand_q, &mut hand_fk).is_ok() {
                    let pts: Vec<[f32; 3]> = (0..hand.link_count())
                        .map(|l| {
                            let local = mount_rot * hand_fk.position(l) + mount_pos;
                            let p = match &flange_pose {
                                Some((r, o)) => r * local + o,
                                None => local,
                            };
                            [p.x as f32, p.y as f32, p.z as f32]
                        })
                        .collect();
                    let strips: Vec<Vec<[f32; 3]>> = hand_chains
                        .iter()
                        .map(|c| c.iter().map(|&l| pts[l]).collect())
                        .collect();
                    rec.log(format!("{base}/hand/links"), &rerun::Points3D::new(pts))
                        .map_err(|e| rr(&e))?;
                    rec.log(
                        format!("{base}/hand/chain"),
                        &rerun::LineStrips3D::new(strips),
                    )
                    .map_err(|e| rr(&e))?;
                }
            }
            let cam = nestdex_copilot::camera_name(k);
            if let Some(frames) = ep.cameras.get(&cam)
                && let Some(i) = frames.steps().iter().position(|&s| s == t)
                && let Some(rgb) = frames.frame(i)
            {
                let image = rerun::Image::from_rgb24(
                    rgb.to_vec(),
                    [frames.width() as u32, frames.height() as u32],
                );
                rec.log(format!("{base}/camera"), &image)
                    .map_err(|e| rr(&e))?;
            }
        }
        for e in ep.events.iter().filter(|e| e.step == t) {
            let text = format!(
                "{:?}{} value {}",
                e.kind,
                e.pair.map_or(String::new(), |p| format!(" pair {p}")),
                e.value
            );
            rec.log("events", &rerun::TextLog::new(text))
                .map_err(|e| rr(&e))?;
        }
    }
    rec.flush_blocking().map_err(|e| rr(&e))?;
    Ok(ep.time.len())
}

/// Without the `rerun` feature: an error that says how to build with it.
#[cfg(not(feature = "rerun"))]
pub fn export(
    _desc: &DatasetDescription,
    _ep: &Episode,
    path: &Path,
    _mount: &HandMount,
) -> Result<usize> {
    Err(crate::PlotError::NoRerun {
        path: path.to_path_buf(),
    })
}
