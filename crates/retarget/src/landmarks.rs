//! MediaPipe's 21 hand landmarks, the hand frame built from them, and human key vectors.

use nalgebra::{Matrix3, Vector3};

/// Number of MediaPipe hand landmarks.
pub const LANDMARK_COUNT: usize = 21;

/// The MediaPipe hand landmarks, by index.
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum Landmark {
    Wrist = 0,
    ThumbCmc = 1,
    ThumbMcp = 2,
    ThumbIp = 3,
    ThumbTip = 4,
    IndexMcp = 5,
    IndexPip = 6,
    IndexDip = 7,
    IndexTip = 8,
    MiddleMcp = 9,
    MiddlePip = 10,
    MiddleDip = 11,
    MiddleTip = 12,
    RingMcp = 13,
    RingPip = 14,
    RingDip = 15,
    RingTip = 16,
    PinkyMcp = 17,
    PinkyPip = 18,
    PinkyDip = 19,
    PinkyTip = 20,
}

impl Landmark {
    /// All landmarks in index order.
    pub const ALL: [Landmark; LANDMARK_COUNT] = [
        Landmark::Wrist,
        Landmark::ThumbCmc,
        Landmark::ThumbMcp,
        Landmark::ThumbIp,
        Landmark::ThumbTip,
        Landmark::IndexMcp,
        Landmark::IndexPip,
        Landmark::IndexDip,
        Landmark::IndexTip,
        Landmark::MiddleMcp,
        Landmark::MiddlePip,
        Landmark::MiddleDip,
        Landmark::MiddleTip,
        Landmark::RingMcp,
        Landmark::RingPip,
        Landmark::RingDip,
        Landmark::RingTip,
        Landmark::PinkyMcp,
        Landmark::PinkyPip,
        Landmark::PinkyDip,
        Landmark::PinkyTip,
    ];

    /// The landmark's index (0 … 20).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The landmark with index `i`.
    pub fn from_index(i: usize) -> Option<Landmark> {
        Self::ALL.get(i).copied()
    }

    /// MediaPipe's name (`"INDEX_FINGER_TIP"` style).
    pub fn mediapipe_name(self) -> &'static str {
        const NAMES: [&str; LANDMARK_COUNT] = [
            "WRIST",
            "THUMB_CMC",
            "THUMB_MCP",
            "THUMB_IP",
            "THUMB_TIP",
            "INDEX_FINGER_MCP",
            "INDEX_FINGER_PIP",
            "INDEX_FINGER_DIP",
            "INDEX_FINGER_TIP",
            "MIDDLE_FINGER_MCP",
            "MIDDLE_FINGER_PIP",
            "MIDDLE_FINGER_DIP",
            "MIDDLE_FINGER_TIP",
            "RING_FINGER_MCP",
            "RING_FINGER_PIP",
            "RING_FINGER_DIP",
            "RING_FINGER_TIP",
            "PINKY_MCP",
            "PINKY_PIP",
            "PINKY_DIP",
            "PINKY_TIP",
        ];
        NAMES[self.index()]
    }
}

/// Which hand the landmarks belong to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Handedness {
    /// A right hand.
    Right,
    /// A left hand (its frame is the mirror image of the right hand's).
    Left,
}

/// One frame of 21 landmarks in metres (any frame; see [`hand_frame`]).
pub type Landmarks = [Vector3<f64>; LANDMARK_COUNT];

/// Parses one frame from 63 numbers `x0, y0, z0, …, x20, y20, z20`. Returns `None` when a value
/// is NaN or infinite (a missing landmark), so the frame is never passed to a solver.
pub fn landmarks_from_flat(values: &[f64]) -> Option<Landmarks> {
    if values.len() != 3 * LANDMARK_COUNT || !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut lm = [Vector3::zeros(); LANDMARK_COUNT];
    for (i, p) in lm.iter_mut().enumerate() {
        *p = Vector3::new(values[3 * i], values[3 * i + 1], values[3 * i + 2]);
    }
    Some(lm)
}

/// The hand frame built from the wrist and the knuckles, as a rotation whose columns are its
/// x, y, z axes in the landmarks' frame, or `None` for degenerate (collinear) knuckles.
///
/// Right hand: z points from the wrist towards the middle-finger knuckle (towards the
/// fingertips), y from the little-finger knuckle towards the index knuckle (towards the thumb),
/// orthogonalised against z, and x = y × z points out of the palm (the direction the fingers flex
/// towards). This is the convention of the AnyTeleop tools and of the project's hand (palm frame:
/// fingertips +z, thumb side +y, flexion +x). For a left hand y points from the index knuckle
/// towards the little finger, so x still points out of the palm and z to the fingertips while
/// the thumb lies on −y: the mirror image of the right hand, as a mirrored (left) robot hand
/// description expects.
pub fn hand_frame(lm: &Landmarks, hand: Handedness) -> Option<Matrix3<f64>> {
    let wrist = lm[Landmark::Wrist.index()];
    let z = (lm[Landmark::MiddleMcp.index()] - wrist).try_normalize(1e-9)?;
    let across = lm[Landmark::IndexMcp.index()] - lm[Landmark::PinkyMcp.index()];
    let across = match hand {
        Handedness::Right => across,
        Handedness::Left => -across,
    };
    let y = (across - z * z.dot(&across)).try_normalize(1e-9)?;
    let x = y.cross(&z);
    Some(Matrix3::from_columns(&[x, y, z]))
}

/// Expresses landmarks in the hand frame: p' = Rᵀ (p − wrist).
pub fn to_hand_frame(lm: &Landmarks, hand: Handedness) -> Option<Landmarks> {
    let r = hand_frame(lm, hand)?;
    let wrist = lm[Landmark::Wrist.index()];
    let mut out = [Vector3::zeros(); LANDMARK_COUNT];
    for (o, p) in out.iter_mut().zip(lm) {
        *o = r.tr_mul(&(p - wrist));
    }
    Some(out)
}

/// Human key vectors v_i = lm\[task_i\] − lm\[origin_i\], written into `out`.
pub fn key_vectors(lm: &Landmarks, pairs: &[(usize, usize)], out: &mut [Vector3<f64>]) {
    for (o, &(a, b)) in out.iter_mut().zip(pairs) {
        *o = lm[b] - lm[a];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn flat_hand() -> Landmarks {
        // A right hand in its own frame: fingers up +z, thumb towards +y.
        let mut lm = [Vector3::zeros(); LANDMARK_COUNT];
        let knuckle_y = [0.025, 0.008, -0.010, -0.028];
        for f in 0..4 {
            for k in 0..4 {
                lm[5 + 4 * f + k] = Vector3::new(0.0, knuckle_y[f], 0.09 + 0.025 * k as f64);
            }
        }
        for k in 0..4 {
            lm[1 + k] = Vector3::new(0.01, 0.03 + 0.015 * k as f64, 0.02 + 0.02 * k as f64);
        }
        lm
    }

    #[test]
    fn frame_of_a_hand_in_its_own_frame_is_identity() {
        let lm = flat_hand();
        let r = hand_frame(&lm, Handedness::Right).unwrap();
        // z is wrist→middle knuckle exactly; y is orthogonalised, so allow a small tilt.
        assert!((r.column(2) - Vector3::new(0.0, 8.0, 90.0).normalize()).norm() < 1e-12);
        assert!((r - Matrix3::identity()).norm() < 0.2);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn frame_follows_a_rotated_and_moved_hand() {
        let lm = flat_hand();
        let rot = Rotation3::from_euler_angles(0.3, -1.1, 2.0);
        let shift = Vector3::new(0.4, -0.2, 1.0);
        let mut moved = lm;
        for p in moved.iter_mut() {
            *p = rot * *p + shift;
        }
        let back = to_hand_frame(&moved, Handedness::Right).unwrap();
        let orig = to_hand_frame(&lm, Handedness::Right).unwrap();
        for (a, b) in back.iter().zip(&orig) {
            assert!((a - b).norm() < 1e-12);
        }
        assert_eq!(back[0], Vector3::zeros());
    }

    #[test]
    fn left_hand_is_mirrored() {
        let mut lm = flat_hand();
        for p in lm.iter_mut() {
            p.y = -p.y;
        }
        let left = to_hand_frame(&lm, Handedness::Left).unwrap();
        let right = to_hand_frame(&flat_hand(), Handedness::Right).unwrap();
        for (l, r) in left.iter().zip(&right) {
            assert!((l - Vector3::new(r.x, -r.y, r.z)).norm() < 1e-12);
        }
        assert!(left[Landmark::ThumbTip.index()].y < 0.0);
    }

    #[test]
    fn names_and_parsing() {
        assert_eq!(Landmark::IndexTip.index(), 8);
        assert_eq!(Landmark::from_index(20), Some(Landmark::PinkyTip));
        assert_eq!(Landmark::ThumbTip.mediapipe_name(), "THUMB_TIP");
        let mut v = vec![0.1; 63];
        assert!(landmarks_from_flat(&v).is_some());
        v[10] = f64::NAN;
        assert!(landmarks_from_flat(&v).is_none());
        assert!(landmarks_from_flat(&v[..60]).is_none());
        let mut degenerate = [Vector3::zeros(); LANDMARK_COUNT];
        degenerate[9] = Vector3::new(0.0, 0.0, 0.1);
        assert!(hand_frame(&degenerate, Handedness::Right).is_none());
    }
}
