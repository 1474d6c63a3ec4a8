//! A kinematic stub platform: devices that track their commands with a first-order lag, scripted
//! leader arm and clutch, a camera that draws the arm's state, and fault injection. Enough to
//! run every path of the copilot without a simulator or a robot.

use nestdex_core::{ClutchReading, JointState};

use crate::traits::{
    Camera, Clutch, DexterousHand, ErrorKind, ErrorType, FollowerArm, Frame, LeaderArm,
};

/// The stub devices' error.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("stub device '{device}': {message}")]
pub struct StubError {
    /// Which device.
    pub device: &'static str,
    /// What happened.
    pub message: String,
    /// Its kind.
    pub kind: ErrorKind,
}

impl crate::traits::Error for StubError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// When a stub device starts failing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fault {
    /// Fail every exchange from this one on (counted per device, 0-based); None: never.
    pub after: Option<u64>,
    /// The kind of failure.
    pub kind: Option<ErrorKind>,
}

fn check_fault(device: &'static str, fault: &Fault, calls: &mut u64) -> Result<(), StubError> {
    let n = *calls;
    *calls += 1;
    match fault.after {
        Some(a) if n >= a => Err(StubError {
            device,
            message: format!("stopped answering at exchange {n}"),
            kind: fault.kind.unwrap_or(ErrorKind::Timeout),
        }),
        _ => Ok(()),
    }
}

/// A joint-position device that tracks its command with a first-order lag:
/// q ← q + α·(command − q) each exchange; effort = stiffness · (command − q).
#[derive(Clone, Debug)]
pub struct LagServo {
    name: &'static str,
    q: Vec<f64>,
    target: Vec<f64>,
    alpha: f64,
    stiffness: f64,
    limits: Vec<(f64, f64)>,
    /// Fault injection.
    pub fault: Fault,
    calls: u64,
}

impl LagServo {
    /// A servo at `start` with lag coefficient `alpha` ∈ (0, 1] and the given limits.
    pub fn new(name: &'static str, start: Vec<f64>, limits: Vec<(f64, f64)>, alpha: f64) -> Self {
        LagServo {
            name,
            target: start.clone(),
            q: start,
            alpha: alpha.clamp(1e-6, 1.0),
            stiffness: 1.0,
            limits,
            fault: Fault::default(),
            calls: 0,
        }
    }

    /// The last command received.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    /// The present joint positions (what `read_state` would report, without counting as a
    /// device exchange).
    pub fn position(&self) -> &[f64] {
        &self.q
    }

    fn command_impl(&mut self, q: &[f64]) -> Result<(), StubError> {
        check_fault(self.name, &self.fault, &mut self.calls)?;
        if q.len() != self.q.len() || !q.iter().all(|v| v.is_finite()) {
            return Err(StubError {
                device: self.name,
                message: format!("invalid command of {} values", q.len()),
                kind: ErrorKind::InvalidCommand,
            });
        }
        if let Some(j) = q
            .iter()
            .zip(&self.limits)
            .position(|(v, (lo, hi))| v < lo || v > hi)
        {
            return Err(StubError {
                device: self.name,
                message: format!(
                    "joint {j} command {} outside [{}, {}]",
                    q[j], self.limits[j].0, self.limits[j].1
                ),
                kind: ErrorKind::LimitViolation,
            });
        }
        self.target.copy_from_slice(q);
        for (x, t) in self.q.iter_mut().zip(&self.target) {
            *x += self.alpha * (t - *x);
        }
        Ok(())
    }

    fn read_impl(&mut self, state: &mut JointState) -> Result<(), StubError> {
        check_fault(self.name, &self.fault, &mut self.calls)?;
        state.q.clear();
        state.q.extend_from_slice(&self.q);
        state.effort.clear();
        state.effort.extend(
            self.target
                .iter()
                .zip(&self.q)
                .map(|(t, q)| self.stiffness * (t - q)),
        );
        Ok(())
    }
}

impl ErrorType for LagServo {
    type Error = StubError;
}

impl FollowerArm for LagServo {
    fn dof(&self) -> usize {
        self.q.len()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), StubError> {
        self.command_impl(q)
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), StubError> {
        self.read_impl(state)
    }
}

impl DexterousHand for LagServo {
    fn dof(&self) -> usize {
        self.q.len()
    }
    fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    fn command(&mut self, q: &[f64]) -> Result<(), StubError> {
        self.command_impl(q)
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), StubError> {
        self.read_impl(state)
    }
}

/// A leader arm replaying a scripted joint trajectory (the last row is held at the end).
#[derive(Clone, Debug)]
pub struct ScriptedLeader {
    rows: Vec<Vec<f64>>,
    step: usize,
    /// Fault injection.
    pub fault: Fault,
    calls: u64,
}

impl ScriptedLeader {
    /// A leader following `rows` (one per control step, all of the same length, at least one).
    pub fn new(rows: Vec<Vec<f64>>) -> Self {
        ScriptedLeader {
            rows,
            step: 0,
            fault: Fault::default(),
            calls: 0,
        }
    }
}

impl ErrorType for ScriptedLeader {
    type Error = StubError;
}

impl LeaderArm for ScriptedLeader {
    fn dof(&self) -> usize {
        self.rows.first().map_or(0, Vec::len)
    }
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), StubError> {
        check_fault("leader", &self.fault, &mut self.calls)?;
        let row = &self.rows[self.step.min(self.rows.len() - 1)];
        if q.len() != row.len() {
            return Err(StubError {
                device: "leader",
                message: "wrong buffer length".into(),
                kind: ErrorKind::InvalidCommand,
            });
        }
        q.copy_from_slice(row);
        self.step += 1;
        Ok(())
    }
}

/// A clutch replaying a scripted profile (the last value is held at the end).
#[derive(Clone, Debug)]
pub struct ScriptedClutch {
    values: Vec<f64>,
    step: usize,
    /// Fault injection.
    pub fault: Fault,
    calls: u64,
}

impl ScriptedClutch {
    /// A clutch following `values` (one per control step, at least one).
    pub fn new(values: Vec<f64>) -> Self {
        ScriptedClutch {
            values,
            step: 0,
            fault: Fault::default(),
            calls: 0,
        }
    }
}

impl ErrorType for ScriptedClutch {
    type Error = StubError;
}

impl Clutch for ScriptedClutch {
    fn read(&mut self) -> Result<ClutchReading, StubError> {
        check_fault("clutch", &self.fault, &mut self.calls)?;
        let v = self.values[self.step.min(self.values.len() - 1)];
        self.step += 1;
        Ok(ClutchReading(v))
    }
}

/// A camera that draws a vertical bar whose column follows a value the caller sets (for example
/// the first arm joint), on a background whose colour names a scene. Good enough to test that
/// images reach the recorder and a selector, not a rendering of the world.
#[derive(Clone, Debug)]
pub struct StubCamera {
    width: usize,
    height: usize,
    /// Position of the bar in [0, 1].
    pub bar: f64,
    /// Background colour.
    pub background: [u8; 3],
    time: f64,
    /// Seconds between frames.
    pub period: f64,
    /// Fault injection.
    pub fault: Fault,
    calls: u64,
}

impl StubCamera {
    /// A `width × height` camera.
    pub fn new(width: usize, height: usize) -> Self {
        StubCamera {
            width,
            height,
            bar: 0.5,
            background: [40, 40, 40],
            time: 0.0,
            period: 0.05,
            fault: Fault::default(),
            calls: 0,
        }
    }
}

impl ErrorType for StubCamera {
    type Error = StubError;
}

impl Camera for StubCamera {
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), StubError> {
        check_fault("camera", &self.fault, &mut self.calls)?;
        frame.image.width = self.width;
        frame.image.height = self.height;
        frame.image.rgb.clear();
        let col = (self.bar.clamp(0.0, 1.0) * (self.width - 1) as f64).round() as usize;
        for _y in 0..self.height {
            for x in 0..self.width {
                let px = if x.abs_diff(col) <= 1 {
                    [250, 250, 250]
                } else {
                    self.background
                };
                frame.image.rgb.extend_from_slice(&px);
            }
        }
        frame.timestamp = self.time;
        self.time += self.period;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::traits::Error as _;

    #[test]
    fn lag_servo_tracks_and_reports_effort() {
        let mut s = LagServo::new("hand", vec![0.0; 2], vec![(-1.0, 1.0); 2], 0.5);
        let mut st = JointState::zeros(2);
        DexterousHand::command(&mut s, &[1.0, -1.0]).unwrap();
        DexterousHand::read_state(&mut s, &mut st).unwrap();
        assert_eq!(st.q, vec![0.5, -0.5]);
        assert_eq!(st.effort, vec![0.5, -0.5]);
        let e = DexterousHand::command(&mut s, &[2.0, 0.0]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::LimitViolation);
        let e = DexterousHand::command(&mut s, &[f64::NAN, 0.0]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidCommand);
    }

    #[test]
    fn faults_start_where_injected() {
        let mut c = ScriptedClutch::new(vec![0.0, 0.5, 1.0]);
        c.fault = Fault {
            after: Some(2),
            kind: Some(ErrorKind::Disconnected),
        };
        assert_eq!(c.read().unwrap(), ClutchReading(0.0));
        assert_eq!(c.read().unwrap(), ClutchReading(0.5));
        let e = c.read().unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        assert!(e.to_string().contains("clutch"));
    }

    #[test]
    fn camera_draws_the_bar_where_asked() {
        let mut cam = StubCamera::new(8, 2);
        cam.bar = 1.0;
        let mut f = Frame {
            image: nestdex_core::RgbImage {
                width: 0,
                height: 0,
                rgb: vec![],
            },
            timestamp: 0.0,
        };
        cam.read_frame(&mut f).unwrap();
        assert_eq!(f.image.rgb.len(), 8 * 2 * 3);
        assert_eq!(&f.image.rgb[7 * 3..7 * 3 + 3], &[250, 250, 250]);
        assert_eq!(&f.image.rgb[0..3], &[40, 40, 40]);
        let mut l = ScriptedLeader::new(vec![vec![0.1], vec![0.2]]);
        let mut q = [0.0];
        l.read_positions(&mut q).unwrap();
        l.read_positions(&mut q).unwrap();
        l.read_positions(&mut q).unwrap();
        assert_eq!(q, [0.2]);
    }
}
