//! A synthetic right human hand: the "demonstrator" of the simulator's hand-skill demos.
//!
//! A human closes their hand on an object at a human pace; the 21 MediaPipe landmarks of that
//! hand are what a camera rig would triangulate, and `nestdex-retarget` turns them into robot
//! hand commands. This module is the human side:
//!
//! * [`HumanHand`]: a parametric adult right hand (bone lengths from published anthropometry,
//!   scaled by `size`) that turns a [`HandPose`] (joint angles) into the 21 landmarks, in the
//!   hand frame the retargeter expects ([`HumanHand::landmarks`]) or placed anywhere by a wrist
//!   pose ([`HumanHand::landmarks_at`]);
//! * [`HumanSkill`] and [`pose`]: skill templates (power grasp, pinch) as smooth monotone
//!   functions of per-finger closure (0 = open, 1 = fully closed for that skill), so a
//!   demonstrator can stop any finger where it touches the object;
//! * [`HumanTiming`]: a human pace with variability from a seed: a small start delay, a
//!   minimum-jerk rise over 1.2–2.0 s, per-finger lags (the little finger last) and a
//!   physiological tremor (8–12 Hz, ≈ 0.01 rad at the joints, ≈ 1 mm at the wrist);
//! * [`landmark_sequence`] / [`landmark_sequence_at`]: all of it sampled at a frame rate.
//!
//! # Frames
//!
//! [`HumanHand::landmarks`] returns landmarks in metres in the hand frame of
//! [`nestdex_retarget::landmarks::hand_frame`] for a right hand: origin at the wrist landmark,
//! z from the wrist towards the middle-finger MCP (towards the fingertips), y from the little
//! finger's MCP towards the index MCP (towards the thumb, orthogonalised against z), x = y × z
//! out of the palm (the side the fingers flex towards). Because the palm is rigid in this model
//! (the wrist and the four finger MCPs do not move with the pose), `to_hand_frame` of these
//! landmarks is the identity for every pose, and for a flat hand the fingers lie in the y–z
//! plane, fingertips along +z.
//!
//! # Anthropometry
//!
//! Lengths are fractions of the hand length HL (distal wrist crease to the middle fingertip);
//! size 1 is HL = [`NOMINAL_HAND_LENGTH`] = 0.185 m, between the adult male (≈ 0.189 m) and
//! female (≈ 0.174 m) means of Pheasant & Haslegrave, *Bodyspace* (3rd ed., 2006). The
//! joint-centre-to-joint-centre segment lengths are the hand-length coefficients of Buchholz,
//! Armstrong & Goldstein, "Anthropometric data for describing the kinematics of the human hand",
//! *Ergonomics* 35(3), 261–273 (1992):
//!
//! | digit  | metacarpal | proximal | middle | distal |
//! |--------|-----------:|---------:|-------:|-------:|
//! | thumb  | 0.251      | 0.196    | —      | 0.158  |
//! | index  | (0.374)    | 0.265    | 0.143  | 0.097  |
//! | middle | (0.373)    | 0.277    | 0.170  | 0.108  |
//! | ring   | (0.336)    | 0.259    | 0.165  | 0.107  |
//! | little | (0.295)    | 0.206    | 0.117  | 0.093  |
//!
//! MediaPipe's wrist landmark is not a carpometacarpal joint, so the finger metacarpals (in
//! brackets) are not used as such; the finger MCPs are placed from the wrist instead:
//! distal (z) 0.445 HL for the middle finger (so its flat fingertip lies exactly HL from the
//! wrist), 0.435 (index), 0.415 (ring), 0.390 (little), which puts the fingertips 11, 10 and
//! 26 mm behind their neighbours as measured by Chatzioglou, Pınar & Govsa, *Anat. Cell Biol.*
//! 57(2), 2024 (10.7, 10.8, 25.6 mm); radial (y) +0.125, 0, −0.105, −0.195 HL (joint centres
//! 59 mm apart from index to little, about 0.7 of a hand breadth); and a small transverse
//! metacarpal arch, ring and little MCPs 0.012 and 0.030 HL towards the palm. The fingers fan
//! out by +0.08, 0, −0.07, −0.16 rad in the flat hand. The thumb's CMC joint sits 0.03 HL
//! palmar, 0.14 HL radial and 0.13 HL distal of the wrist (3.6 cm from it, close to the 3.8 cm
//! of the project's recorded MediaPipe frames), its metacarpal pointing 0.80 rad (46°) radially
//! from the middle finger's axis in the flat hand.

use nalgebra::{Matrix3, Vector3};
use nestdex_retarget::landmarks::{Handedness, LANDMARK_COUNT, Landmark, Landmarks, hand_frame};
use serde::{Deserialize, Serialize};

use crate::geometry::{Pose, rot_x, rot_y, rot_z};
use crate::rng::Rng;

/// Hand length (wrist crease to middle fingertip, m) of a size-1 hand.
pub const NOMINAL_HAND_LENGTH: f64 = 0.185;

/// The default DIP : PIP flexion coupling of the fingers (DIP ≈ 2/3 PIP).
pub const DIP_PIP_RATIO: f64 = 2.0 / 3.0;

/// Smallest accepted [`HumanHand`] size.
pub const MIN_SIZE: f64 = 0.5;
/// Largest accepted [`HumanHand`] size.
pub const MAX_SIZE: f64 = 2.0;

/// Number of joint angles in a [`HandPose`] (4 thumb + 4 × 4 fingers).
pub const POSE_ANGLES: usize = 20;

/// Thumb metacarpal, proximal and distal phalanx lengths / HL (Buchholz et al. 1992).
const THUMB_SEGMENTS: [f64; 3] = [0.251, 0.196, 0.158];
/// Proximal, middle and distal phalanx lengths / HL, index … little (Buchholz et al. 1992).
const FINGER_SEGMENTS: [[f64; 3]; 4] = [
    [0.265, 0.143, 0.097],
    [0.277, 0.170, 0.108],
    [0.259, 0.165, 0.107],
    [0.206, 0.117, 0.093],
];
/// Finger MCP joint centres / HL in the model frame (palmar x, radial y, distal z).
const MCP_POSITIONS: [[f64; 3]; 4] = [
    [0.0, 0.125, 0.435],
    [0.0, 0.0, 0.445],
    [0.012, -0.105, 0.415],
    [0.030, -0.195, 0.390],
];
/// Rest fan-out of the fingers in the palm plane (rad, positive towards the thumb).
const FINGER_SPLAY: [f64; 4] = [0.08, 0.0, -0.07, -0.16];
/// Thumb CMC joint centre / HL in the model frame.
const THUMB_CMC: [f64; 3] = [0.03, 0.14, 0.13];
/// Rest direction of the thumb metacarpal: radial angle from +z (rad).
const THUMB_REST_RADIAL: f64 = 0.80;
/// Rest pronation of the thumb about its own axis (rad): how far its flexion plane is turned
/// from the palm normal towards the fingers in the flat hand.
const THUMB_REST_PRONATION: f64 = 1.0;
/// CMC flexion across the palm per radian of opposition.
const THUMB_OPP_FLEXION: f64 = 0.35;
/// Extra pronation of the thumb per radian of opposition.
const THUMB_OPP_PRONATION: f64 = 0.5;

/// Joint angles (rad) of one finger (index … little). Positive flexion curls the finger
/// towards the palm; positive abduction turns it towards the thumb (radially), on top of the
/// finger's rest fan-out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FingerPose {
    /// MCP flexion.
    pub mcp: f64,
    /// PIP flexion.
    pub pip: f64,
    /// DIP flexion (see [`FingerPose::coupled`] for the usual coupling to PIP).
    pub dip: f64,
    /// Abduction at the MCP, towards the thumb (radial) positive.
    pub abduction: f64,
}

impl FingerPose {
    /// A finger pose with the DIP coupled to the PIP: dip = [`DIP_PIP_RATIO`] · pip.
    pub fn coupled(mcp: f64, pip: f64, abduction: f64) -> Self {
        FingerPose {
            mcp,
            pip,
            dip: DIP_PIP_RATIO * pip,
            abduction,
        }
    }
}

/// Joint angles (rad) of the thumb.
///
/// * `opposition`: the CMC rotation that brings the thumb out of the palm plane and in front of
///   the palm (palmar abduction, with a coupled CMC flexion across the palm of 0.35 rad and an
///   axial pronation of 0.5 rad per radian, so the thumb pad turns towards the finger pads);
/// * `abduction`: radial abduction in the palm plane (away from the index finger);
/// * `mcp`, `ip`: flexion of the MCP and IP joints (the thumb's own flexion).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ThumbPose {
    /// CMC opposition (palmar abduction with coupled flexion and pronation).
    pub opposition: f64,
    /// CMC radial abduction, away from the index finger positive.
    pub abduction: f64,
    /// MCP flexion.
    pub mcp: f64,
    /// IP flexion.
    pub ip: f64,
}

/// A whole-hand pose: the thumb and the four fingers (index, middle, ring, little). The zero
/// pose ([`HandPose::flat`]) is the flat open hand, fingers fanned out naturally.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HandPose {
    /// The thumb.
    pub thumb: ThumbPose,
    /// Index, middle, ring and little finger.
    pub fingers: [FingerPose; 4],
}

impl HandPose {
    /// The flat open hand (every angle zero).
    pub fn flat() -> Self {
        HandPose::default()
    }

    /// The 20 angles as an array: thumb `[opposition, abduction, mcp, ip]`, then per finger
    /// (index … little) `[mcp, abduction, pip, dip]`.
    pub fn to_array(&self) -> [f64; POSE_ANGLES] {
        let mut a = [0.0; POSE_ANGLES];
        let t = &self.thumb;
        a[..4].copy_from_slice(&[t.opposition, t.abduction, t.mcp, t.ip]);
        for (f, p) in self.fingers.iter().enumerate() {
            a[4 + 4 * f..8 + 4 * f].copy_from_slice(&[p.mcp, p.abduction, p.pip, p.dip]);
        }
        a
    }

    /// The inverse of [`HandPose::to_array`].
    pub fn from_array(a: &[f64; POSE_ANGLES]) -> Self {
        let mut fingers = [FingerPose::default(); 4];
        for (f, p) in fingers.iter_mut().enumerate() {
            let b = &a[4 + 4 * f..8 + 4 * f];
            *p = FingerPose {
                mcp: b[0],
                abduction: b[1],
                pip: b[2],
                dip: b[3],
            };
        }
        HandPose {
            thumb: ThumbPose {
                opposition: a[0],
                abduction: a[1],
                mcp: a[2],
                ip: a[3],
            },
            fingers,
        }
    }

    /// Whether every angle is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// A parametric adult right human hand producing MediaPipe's 21 landmarks (see the module
/// documentation for the bone lengths and the frame).
#[derive(Clone, Debug, PartialEq)]
pub struct HumanHand {
    size: f64,
    /// Rotation whose columns are the hand-frame axes in the model frame.
    frame: Matrix3<f64>,
}

impl Default for HumanHand {
    /// The size-1 hand (hand length 0.185 m).
    fn default() -> Self {
        HumanHand::new(1.0).unwrap_or_else(|| HumanHand {
            size: 1.0,
            frame: Matrix3::identity(),
        })
    }
}

impl HumanHand {
    /// A hand scaled by `size` (1 = hand length 0.185 m; adults span about 0.9–1.1), or `None`
    /// unless `size` is finite and within [[`MIN_SIZE`], [`MAX_SIZE`]].
    pub fn new(size: f64) -> Option<Self> {
        if !(size.is_finite() && (MIN_SIZE..=MAX_SIZE).contains(&size)) {
            return None;
        }
        let mut hand = HumanHand {
            size,
            frame: Matrix3::identity(),
        };
        // The palm is rigid, so the hand frame of the flat hand is the hand frame of every pose.
        let model = hand.model_landmarks(&HandPose::flat());
        hand.frame = hand_frame(&model, Handedness::Right)?;
        Some(hand)
    }

    /// The size factor.
    pub fn size(&self) -> f64 {
        self.size
    }

    /// Hand length, wrist crease to middle fingertip (m).
    pub fn hand_length(&self) -> f64 {
        self.size * NOMINAL_HAND_LENGTH
    }

    /// Distances between consecutive landmarks of each digit's MediaPipe chain (m), thumb
    /// first: thumb `[wrist→CMC, CMC→MCP, MCP→IP, IP→tip]`, fingers
    /// `[wrist→MCP, MCP→PIP, PIP→DIP, DIP→tip]`. They hold for every pose.
    pub fn bone_lengths(&self) -> [[f64; 4]; 5] {
        let hl = self.hand_length();
        let mut out = [[0.0; 4]; 5];
        out[0][0] = Vector3::from(THUMB_CMC).norm() * hl;
        for k in 0..3 {
            out[0][k + 1] = THUMB_SEGMENTS[k] * hl;
        }
        for f in 0..4 {
            out[f + 1][0] = Vector3::from(MCP_POSITIONS[f]).norm() * hl;
            for k in 0..3 {
                out[f + 1][k + 1] = FINGER_SEGMENTS[f][k] * hl;
            }
        }
        out
    }

    /// The 21 landmarks (m) of `pose` in the hand frame (wrist at the origin; see the module
    /// documentation). Non-finite angles give non-finite landmarks, which the retargeter's
    /// `SequenceRetargeter::step` skips.
    pub fn landmarks(&self, pose: &HandPose) -> Landmarks {
        let mut lm = self.model_landmarks(pose);
        for p in lm.iter_mut() {
            *p = self.frame.tr_mul(p);
        }
        lm
    }

    /// The landmarks of `pose` placed by `wrist` (hand frame → world: `wrist.rot` maps hand-frame
    /// vectors into the world, `wrist.pos` is where the wrist landmark lies), e.g. to project
    /// them into cameras for triangulation tests.
    pub fn landmarks_at(&self, pose: &HandPose, wrist: &Pose) -> Landmarks {
        let mut lm = self.landmarks(pose);
        for p in lm.iter_mut() {
            *p = wrist.apply(p);
        }
        lm
    }

    /// Landmarks in the model frame (before the hand-frame correction of the palm arch).
    fn model_landmarks(&self, pose: &HandPose) -> Landmarks {
        let hl = self.hand_length();
        let mut lm = [Vector3::zeros(); LANDMARK_COUNT];
        let z = Vector3::z();

        // Thumb: CMC → MCP → IP → tip.
        let t = &pose.thumb;
        let cmc = Vector3::from(THUMB_CMC) * hl;
        let rest = rot_x(-THUMB_REST_RADIAL);
        let r_cmc = rest
            * rot_x(-t.abduction)
            * rot_y(t.opposition)
            * rot_x(THUMB_OPP_FLEXION * t.opposition)
            * rot_z(-(THUMB_REST_PRONATION + THUMB_OPP_PRONATION * t.opposition));
        let mcp = cmc + r_cmc * z * (THUMB_SEGMENTS[0] * hl);
        let r_mcp = r_cmc * rot_y(t.mcp);
        let ip = mcp + r_mcp * z * (THUMB_SEGMENTS[1] * hl);
        let r_ip = r_mcp * rot_y(t.ip);
        let tip = ip + r_ip * z * (THUMB_SEGMENTS[2] * hl);
        lm[Landmark::ThumbCmc.index()] = cmc;
        lm[Landmark::ThumbMcp.index()] = mcp;
        lm[Landmark::ThumbIp.index()] = ip;
        lm[Landmark::ThumbTip.index()] = tip;

        // Fingers: MCP → PIP → DIP → tip, flexing about the finger's own lateral axis.
        for (f, p) in pose.fingers.iter().enumerate() {
            let base = Landmark::IndexMcp.index() + 4 * f;
            let seg = FINGER_SEGMENTS[f];
            let mcp = Vector3::from(MCP_POSITIONS[f]) * hl;
            let r1 = rot_x(-(FINGER_SPLAY[f] + p.abduction)) * rot_y(p.mcp);
            let pip = mcp + r1 * z * (seg[0] * hl);
            let r2 = r1 * rot_y(p.pip);
            let dip = pip + r2 * z * (seg[1] * hl);
            let r3 = r2 * rot_y(p.dip);
            let tip = dip + r3 * z * (seg[2] * hl);
            lm[base] = mcp;
            lm[base + 1] = pip;
            lm[base + 2] = dip;
            lm[base + 3] = tip;
        }
        lm
    }
}

/// A human hand skill template.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HumanSkill {
    /// Power (wrap) grasp: all fingers flex together while the thumb opposes and wraps. Fully
    /// closed (a loose fist, the thumb over the middle phalanges): finger MCPs 1.30–1.42 rad
    /// (index → little), PIPs 1.50–1.55 rad, DIPs 2/3 of that; thumb opposition 0.95, MCP
    /// 0.55, IP 0.60 rad.
    Grasp,
    /// Tip pinch: the thumb tip meets the index tip, the other fingers curl lightly. Fully
    /// closed: index MCP 0.80, PIP 1.00, DIP 0.67 rad; thumb opposition 0.90, MCP 0.30, IP
    /// 0.40 rad (tips 1.1 cm apart, pad to pad); middle, ring and little MCP 0.45, PIP 0.55 rad.
    Pinch,
}

/// Fully closed grasp (no object in the way: a loose fist with the thumb over the fingers),
/// per digit in [`HandPose::to_array`] order: thumb `[opposition, abduction, mcp, ip]`, fingers
/// `[mcp, abduction, pip, dip]`.
const GRASP_CLOSED: [[f64; 4]; 5] = [
    [0.95, 0.0, 0.55, 0.60],
    [1.30, -0.03, 1.55, 1.55 * DIP_PIP_RATIO],
    [1.32, 0.0, 1.55, 1.55 * DIP_PIP_RATIO],
    [1.36, 0.03, 1.55, 1.55 * DIP_PIP_RATIO],
    [1.42, 0.06, 1.50, 1.50 * DIP_PIP_RATIO],
];

/// Fully closed tip pinch (thumb and index tips about 1.1 cm apart, i.e. pad to pad; the other
/// fingers lightly curled), same layout as [`GRASP_CLOSED`].
const PINCH_CLOSED: [[f64; 4]; 5] = [
    [0.90, 0.0, 0.30, 0.40],
    [0.80, 0.0, 1.00, DIP_PIP_RATIO],
    [0.45, 0.0, 0.55, 0.55 * DIP_PIP_RATIO],
    [0.45, 0.0, 0.55, 0.55 * DIP_PIP_RATIO],
    [0.45, 0.0, 0.55, 0.55 * DIP_PIP_RATIO],
];

/// Leading easing c·(1 + k(1 − c)), k = 0.4: 0 → 0, 1 → 1, slope ≥ 0.6 (monotone).
fn lead(c: f64) -> f64 {
    c * (1.0 + 0.4 * (1.0 - c))
}

/// Lagging easing c·(1 − k(1 − c)), k = 0.4: 0 → 0, 1 → 1, slope ≥ 0.6 (monotone).
fn lag(c: f64) -> f64 {
    c * (1.0 - 0.4 * (1.0 - c))
}

impl HumanSkill {
    /// Both skills.
    pub const ALL: [HumanSkill; 2] = [HumanSkill::Grasp, HumanSkill::Pinch];

    /// The skill's name (`"grasp"`, `"pinch"`).
    pub fn name(self) -> &'static str {
        match self {
            HumanSkill::Grasp => "grasp",
            HumanSkill::Pinch => "pinch",
        }
    }

    /// The fully closed angles per digit (the open pose is [`HandPose::flat`]).
    fn closed(self) -> [[f64; 4]; 5] {
        match self {
            HumanSkill::Grasp => GRASP_CLOSED,
            HumanSkill::Pinch => PINCH_CLOSED,
        }
    }

    /// The hand pose at per-finger closure `closure` (thumb, index, middle, ring, little), each
    /// clamped to [0, 1] (a non-finite value counts as 0): 0 is the flat open hand, 1 the
    /// skill's fully closed pose. Every angle is a smooth (polynomial) monotone function of its
    /// own finger's closure and of nothing else: the MCPs and the thumb's opposition lead, the
    /// thumb's MCP and IP lag, the PIPs and DIPs follow linearly.
    pub fn pose(self, closure: [f64; 5]) -> HandPose {
        let c = closure.map(|c| {
            if c.is_finite() {
                c.clamp(0.0, 1.0)
            } else {
                0.0
            }
        });
        let closed = self.closed();
        let mut a = [0.0; POSE_ANGLES];
        for (j, v) in a.iter_mut().enumerate() {
            let (digit, role) = (j / 4, j % 4);
            let e = match (digit, role) {
                (0, 0) => lead(c[0]),
                (0, 1) => c[0],
                (0, _) => lag(c[0]),
                (f, 0) => lead(c[f]),
                (f, _) => c[f],
            };
            // Open is the flat hand (all zeros), so the angle is closed · easing.
            *v = closed[digit][role] * e;
        }
        HandPose::from_array(&a)
    }
}

/// The hand pose of `skill` at per-finger closure `closure` (see [`HumanSkill::pose`]).
pub fn pose(skill: HumanSkill, closure: [f64; 5]) -> HandPose {
    skill.pose(closure)
}

/// One sinusoidal tremor component: `amplitude · sin(2π·frequency_hz·t + phase)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TremorComponent {
    /// Amplitude (rad for joints, m for the wrist).
    pub amplitude: f64,
    /// Frequency (Hz).
    pub frequency_hz: f64,
    /// Phase (rad).
    pub phase: f64,
}

impl TremorComponent {
    /// The component's value at time `t` (s).
    pub fn at(&self, t: f64) -> f64 {
        self.amplitude * (std::f64::consts::TAU * self.frequency_hz * t + self.phase).sin()
    }
}

/// Physiological tremor: one component per joint angle (in [`HandPose::to_array`] order) and
/// one per wrist axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tremor {
    /// Per joint angle (rad).
    pub joints: [TremorComponent; POSE_ANGLES],
    /// Per wrist axis x, y, z (m).
    pub wrist: [TremorComponent; 3],
}

impl Tremor {
    /// No tremor at all.
    pub fn none() -> Self {
        Tremor::default()
    }

    /// Draws a tremor: one frequency for the hand in 8–12 Hz (each component detuned by up to
    /// ±0.3 Hz), joint amplitudes 0.005–0.012 rad, wrist amplitudes 0.5–1.2 mm, random phases.
    pub fn sample(rng: &mut Rng) -> Self {
        let f0 = rng.range(8.0, 12.0);
        let mut draw = |lo: f64, hi: f64| TremorComponent {
            amplitude: rng.range(lo, hi),
            frequency_hz: f0 + rng.range(-0.3, 0.3),
            phase: rng.range(0.0, std::f64::consts::TAU),
        };
        let mut joints = [TremorComponent::default(); POSE_ANGLES];
        for j in joints.iter_mut() {
            *j = draw(0.005, 0.012);
        }
        let mut wrist = [TremorComponent::default(); 3];
        for w in wrist.iter_mut() {
            *w = draw(0.0005, 0.0012);
        }
        Tremor { joints, wrist }
    }

    /// Joint-angle offsets at time `t` (rad), in [`HandPose::to_array`] order.
    pub fn joint_offsets(&self, t: f64) -> [f64; POSE_ANGLES] {
        self.joints.map(|c| c.at(t))
    }

    /// `pose` with the joint-angle offsets at time `t` added.
    pub fn apply(&self, pose: &HandPose, t: f64) -> HandPose {
        let mut a = pose.to_array();
        for (v, o) in a.iter_mut().zip(self.joint_offsets(t)) {
            *v += o;
        }
        HandPose::from_array(&a)
    }

    /// Wrist displacement at time `t` (m).
    pub fn wrist_offset(&self, t: f64) -> Vector3<f64> {
        Vector3::new(
            self.wrist[0].at(t),
            self.wrist[1].at(t),
            self.wrist[2].at(t),
        )
    }
}

/// A human pace: when each finger closes, how fast, and the tremor on top.
///
/// Finger f's closure at time t (s) is the minimum-jerk profile
/// s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ of τ = (t − delay_s − lags_s\[f\]) / duration_s clamped to [0, 1]:
/// exactly 0 until the finger starts, exactly 1 once it has finished, with zero velocity and
/// acceleration at both ends.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HumanTiming {
    /// Reaction delay before any finger moves (s).
    pub delay_s: f64,
    /// Duration of each finger's rise from 0 to 1 (s).
    pub duration_s: f64,
    /// Per-finger extra delay after `delay_s` (s), thumb, index, middle, ring, little.
    pub lags_s: [f64; 5],
    /// Tremor added by [`HumanTiming::apply_tremor`].
    pub tremor: Tremor,
}

impl Default for HumanTiming {
    /// [`HumanTiming::nominal`].
    fn default() -> Self {
        HumanTiming::nominal()
    }
}

impl HumanTiming {
    /// The middle of the human range with no tremor: 0.15 s delay, 1.6 s rise, lags 0.02 s
    /// (thumb), 0, 0.02, 0.04, 0.08 s (index … little).
    pub fn nominal() -> Self {
        HumanTiming {
            delay_s: 0.15,
            duration_s: 1.6,
            lags_s: [0.02, 0.0, 0.02, 0.04, 0.08],
            tremor: Tremor::none(),
        }
    }

    /// A human pace drawn from `seed` (deterministic): delay 0.05–0.30 s, rise 1.2–2.0 s, lags
    /// thumb 0–0.05 s, index 0–0.02 s, then each finger 0–0.03 s after its radial neighbour and
    /// the little finger 0.02–0.06 s after the ring finger (so index ≤ middle ≤ ring < little),
    /// and a tremor from [`Tremor::sample`].
    pub fn sample(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let delay_s = rng.range(0.05, 0.30);
        let duration_s = rng.range(1.2, 2.0);
        let thumb = rng.range(0.0, 0.05);
        let index = rng.range(0.0, 0.02);
        let middle = index + rng.range(0.0, 0.03);
        let ring = middle + rng.range(0.0, 0.03);
        let little = ring + rng.range(0.02, 0.06);
        let tremor = Tremor::sample(&mut rng);
        HumanTiming {
            delay_s,
            duration_s,
            lags_s: [thumb, index, middle, ring, little],
            tremor,
        }
    }

    /// The same pace without tremor.
    pub fn without_tremor(mut self) -> Self {
        self.tremor = Tremor::none();
        self
    }

    /// Per-finger closure in [0, 1] at time `t` (s), tremor-free (see the type's documentation).
    /// A non-finite `t` gives 0 for every finger.
    pub fn closure(&self, t: f64) -> [f64; 5] {
        let d = self.rise_s();
        self.lags_s.map(|lag| {
            let start = self.delay_s + lag;
            if t.is_nan() || t <= start {
                0.0
            } else if t >= start + d {
                1.0
            } else {
                let tau = ((t - start) / d).clamp(0.0, 1.0);
                (tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))).clamp(0.0, 1.0)
            }
        })
    }

    /// When the last finger reaches closure 1 (s): from this time on every closure is exactly 1.
    pub fn end_s(&self) -> f64 {
        let d = self.rise_s();
        self.lags_s
            .iter()
            .map(|lag| self.delay_s + lag + d)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The rise duration used (at least 1 µs, so a zero duration is a step).
    fn rise_s(&self) -> f64 {
        self.duration_s.max(1e-6)
    }

    /// `pose` with the tremor's joint offsets at time `t` added.
    pub fn apply_tremor(&self, pose: &HandPose, t: f64) -> HandPose {
        self.tremor.apply(pose, t)
    }

    /// The demonstrator's pose of `skill` at time `t` when nothing stops the fingers: the
    /// template at [`HumanTiming::closure`] with the tremor added.
    pub fn pose(&self, skill: HumanSkill, t: f64) -> HandPose {
        self.apply_tremor(&skill.pose(self.closure(t)), t)
    }
}

/// Frame times k / rate_hz for k = 0, 1, … while k / rate_hz ≤ duration_s (both ends
/// included); empty unless both are finite and positive (duration may be 0: one frame).
fn frame_times(rate_hz: f64, duration_s: f64) -> impl Iterator<Item = f64> {
    let ok = rate_hz.is_finite() && rate_hz > 0.0 && duration_s.is_finite() && duration_s >= 0.0;
    let n = if ok {
        ((duration_s * rate_hz + 1e-9).floor() as usize).saturating_add(1)
    } else {
        0
    };
    (0..n).map(move |k| k as f64 / rate_hz)
}

/// The landmarks of a demonstration of `skill` paced by `timing` (tremor included), sampled at
/// t = k / rate_hz for k = 0, 1, … up to and including `duration_s`, each frame in the hand
/// frame (see [`HumanHand::landmarks`]): ready for `SequenceRetargeter::step`. Empty for a
/// non-positive or non-finite rate or a negative or non-finite duration.
pub fn landmark_sequence(
    hand: &HumanHand,
    skill: HumanSkill,
    timing: &HumanTiming,
    rate_hz: f64,
    duration_s: f64,
) -> Vec<Landmarks> {
    frame_times(rate_hz, duration_s)
        .map(|t| hand.landmarks(&timing.pose(skill, t)))
        .collect()
}

/// Like [`landmark_sequence`], but each frame placed in the world by `wrist(t)` (the hand
/// frame's pose in the world at time t) plus the tremor's wrist displacement, e.g. to project
/// into cameras and test triangulation.
pub fn landmark_sequence_at(
    hand: &HumanHand,
    skill: HumanSkill,
    timing: &HumanTiming,
    rate_hz: f64,
    duration_s: f64,
    mut wrist: impl FnMut(f64) -> Pose,
) -> Vec<Landmarks> {
    frame_times(rate_hz, duration_s)
        .map(|t| {
            let mut w = wrist(t);
            w.pos += timing.tremor.wrist_offset(t);
            hand.landmarks_at(&timing.pose(skill, t), &w)
        })
        .collect()
}
