//! Fault injection for any device: a wrapper that makes a working device time out, disconnect,
//! report non-finite readings or hand back a stale camera frame, at given rates or exchanges,
//! from a seed (the same seed injects the same faults).

use nestdex_core::{ClutchReading, JointState};
use serde::{Deserialize, Serialize};

use crate::factory::{DeviceFactory, OperatorPairs, PairDevices, RobotPair, RobotPairs};
use crate::traits::{
    Camera, Clutch, DexterousHand, Error, ErrorKind, ErrorType, FollowerArm, Frame, LeaderArm,
};

/// What to inject, per device exchange (one read or one command).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InjectionPlan {
    /// Probability that an exchange times out (the device is not called).
    pub timeout: f64,
    /// Probability that a reading carries a NaN (one value of the positions, efforts or the
    /// clutch; the device answered).
    pub nan: f64,
    /// Probability that a camera read leaves the previous frame in place (no error).
    pub stale: f64,
    /// From this exchange on (0-based, counted per device) every exchange reports
    /// [`ErrorKind::Disconnected`].
    pub disconnect_at: Option<u64>,
}

impl InjectionPlan {
    /// Checks the rates are probabilities.
    pub fn validate(&self) -> Result<(), FaultSpecError> {
        for (name, p) in [
            ("timeout", self.timeout),
            ("nan", self.nan),
            ("stale", self.stale),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(FaultSpecError::BadValue {
                    key: name.to_string(),
                    value: p.to_string(),
                    problem: "a rate must be in [0, 1]",
                });
            }
        }
        Ok(())
    }

    /// True when it injects nothing.
    pub fn is_empty(&self) -> bool {
        self.timeout == 0.0 && self.nan == 0.0 && self.stale == 0.0 && self.disconnect_at.is_none()
    }
}

/// What a wrapper injected so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InjectionCounts {
    /// Exchanges seen.
    pub exchanges: u64,
    /// Timeouts injected.
    pub timeouts: u64,
    /// Readings given a NaN.
    pub nans: u64,
    /// Stale camera frames.
    pub stale: u64,
    /// Exchanges refused as disconnected.
    pub disconnected: u64,
}

impl InjectionCounts {
    /// All faults injected.
    pub fn total(&self) -> u64 {
        self.timeouts + self.nans + self.stale + self.disconnected
    }
}

/// An error of an [`Injected`] device: the device's own, or an injected one.
#[derive(Debug, thiserror::Error)]
pub enum InjectedError<E> {
    /// The wrapped device's error.
    #[error(transparent)]
    Device(E),
    /// An injected fault.
    #[error("injected fault at exchange {exchange}: {kind}")]
    Injected {
        /// Its kind.
        kind: ErrorKind,
        /// The device exchange (0-based).
        exchange: u64,
    },
}

impl<E: Error> Error for InjectedError<E> {
    fn kind(&self) -> ErrorKind {
        match self {
            InjectedError::Device(e) => e.kind(),
            InjectedError::Injected { kind, .. } => *kind,
        }
    }
}

/// A device with faults injected by an [`InjectionPlan`]; it implements whichever device trait
/// the wrapped device does.
///
/// ```
/// use nestdex_hardware::inject::{Injected, InjectionPlan};
/// use nestdex_hardware::stub::LagServo;
/// use nestdex_hardware::{Error, ErrorKind, FollowerArm};
///
/// let arm = LagServo::new("arm", vec![0.0; 7], vec![(-1.0, 1.0); 7], 0.5);
/// let plan = InjectionPlan { disconnect_at: Some(3), ..InjectionPlan::default() };
/// let mut arm = Injected::new(arm, plan, 7);
/// for _ in 0..3 {
///     arm.command(&[0.1; 7]).expect("answers before exchange 3");
/// }
/// assert_eq!(arm.command(&[0.1; 7]).unwrap_err().kind(), ErrorKind::Disconnected);
/// assert_eq!(arm.counts().disconnected, 1);
/// ```
#[derive(Clone, Debug)]
pub struct Injected<D> {
    inner: D,
    plan: InjectionPlan,
    rng: nestdex_core::rng::SplitMix64,
    counts: InjectionCounts,
}

/// What the next exchange does.
enum Draw {
    Pass,
    Fail(ErrorKind),
    Nan(u64),
    Stale,
}

impl<D> Injected<D> {
    /// `inner` with `plan`'s faults, drawn from `seed`.
    pub fn new(inner: D, plan: InjectionPlan, seed: u64) -> Self {
        Injected {
            inner,
            plan,
            rng: nestdex_core::rng::SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15),
            counts: InjectionCounts::default(),
        }
    }

    /// The wrapped device.
    pub fn inner(&self) -> &D {
        &self.inner
    }

    /// The wrapped device, mutably.
    pub fn inner_mut(&mut self) -> &mut D {
        &mut self.inner
    }

    /// What was injected so far.
    pub fn counts(&self) -> InjectionCounts {
        self.counts
    }

    fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    fn uniform(&mut self) -> f64 {
        self.rng.uniform()
    }

    /// The draw for one exchange; `nan_ok` and `stale_ok` say what may be injected. Every
    /// exchange draws the same number of values, so the schedule does not depend on the kind
    /// of exchange.
    fn draw(&mut self, nan_ok: bool, stale_ok: bool) -> Draw {
        let n = self.counts.exchanges;
        self.counts.exchanges += 1;
        let (u_timeout, u_nan, u_stale, which) = (
            self.uniform(),
            self.uniform(),
            self.uniform(),
            self.next_u64(),
        );
        if self.plan.disconnect_at.is_some_and(|a| n >= a) {
            self.counts.disconnected += 1;
            return Draw::Fail(ErrorKind::Disconnected);
        }
        if u_timeout < self.plan.timeout {
            self.counts.timeouts += 1;
            return Draw::Fail(ErrorKind::Timeout);
        }
        if stale_ok && u_stale < self.plan.stale {
            self.counts.stale += 1;
            return Draw::Stale;
        }
        if nan_ok && u_nan < self.plan.nan {
            self.counts.nans += 1;
            return Draw::Nan(which);
        }
        Draw::Pass
    }

    fn injected<E>(&self, kind: ErrorKind) -> InjectedError<E> {
        InjectedError::Injected {
            kind,
            exchange: self.counts.exchanges - 1,
        }
    }
}

impl<D> Injected<D> {
    /// A command exchange: an injected failure, or `send` on the device.
    fn command_with<E>(
        &mut self,
        send: impl FnOnce(&mut D) -> Result<(), E>,
    ) -> Result<(), InjectedError<E>> {
        match self.draw(false, false) {
            Draw::Fail(k) => Err(self.injected(k)),
            _ => send(&mut self.inner).map_err(InjectedError::Device),
        }
    }

    /// A joint-state read: an injected failure, or `read` on the device (then perhaps a NaN).
    fn read_state_with<E>(
        &mut self,
        state: &mut JointState,
        read: impl FnOnce(&mut D, &mut JointState) -> Result<(), E>,
    ) -> Result<(), InjectedError<E>> {
        match self.draw(true, false) {
            Draw::Fail(k) => Err(self.injected(k)),
            d => {
                read(&mut self.inner, state).map_err(InjectedError::Device)?;
                if let Draw::Nan(w) = d {
                    poison_state(state, w);
                }
                Ok(())
            }
        }
    }
}

fn poison(values: &mut [f64], which: u64) {
    if !values.is_empty() {
        values[(which % values.len() as u64) as usize] = f64::NAN;
    }
}

fn poison_state(state: &mut JointState, which: u64) {
    let n = (state.q.len() + state.effort.len()) as u64;
    if n == 0 {
        return;
    }
    let i = (which % n) as usize;
    if i < state.q.len() {
        state.q[i] = f64::NAN;
    } else {
        state.effort[i - state.q.len()] = f64::NAN;
    }
}

impl<D: ErrorType> ErrorType for Injected<D> {
    type Error = InjectedError<D::Error>;
}

impl<D: LeaderArm> LeaderArm for Injected<D> {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn read_positions(&mut self, q: &mut [f64]) -> Result<(), Self::Error> {
        match self.draw(true, false) {
            Draw::Fail(k) => Err(self.injected(k)),
            d => {
                self.inner
                    .read_positions(q)
                    .map_err(InjectedError::Device)?;
                if let Draw::Nan(w) = d {
                    poison(q, w);
                }
                Ok(())
            }
        }
    }
}

impl<D: Clutch> Clutch for Injected<D> {
    fn read(&mut self) -> Result<ClutchReading, Self::Error> {
        match self.draw(true, false) {
            Draw::Fail(k) => Err(self.injected(k)),
            d => {
                let r = self.inner.read().map_err(InjectedError::Device)?;
                Ok(if matches!(d, Draw::Nan(_)) {
                    ClutchReading(f64::NAN)
                } else {
                    r
                })
            }
        }
    }
}

impl<D: FollowerArm> FollowerArm for Injected<D> {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error> {
        self.command_with(|d| d.command(q))
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error> {
        self.read_state_with(state, |d, s| d.read_state(s))
    }
}

impl<D: DexterousHand> DexterousHand for Injected<D> {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn limits(&self) -> &[(f64, f64)] {
        self.inner.limits()
    }
    fn command(&mut self, q: &[f64]) -> Result<(), Self::Error> {
        self.command_with(|d| d.command(q))
    }
    fn read_state(&mut self, state: &mut JointState) -> Result<(), Self::Error> {
        self.read_state_with(state, |d, s| d.read_state(s))
    }
}

impl<D: Camera> Camera for Injected<D> {
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn read_frame(&mut self, frame: &mut Frame) -> Result<(), Self::Error> {
        match self.draw(false, frame.image.width > 0) {
            Draw::Fail(k) => Err(self.injected(k)),
            // A stale frame: the previous one stays, its timestamp unchanged.
            Draw::Stale => Ok(()),
            _ => self.inner.read_frame(frame).map_err(InjectedError::Device),
        }
    }
}

/// What a fault specification asks for: rates on every device, and the hand of pair 0
/// disconnecting at a control step (`nestdex collect --inject-faults`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultSpec {
    /// Rates per device exchange (timeouts, non-finite readings, stale frames).
    pub rates: InjectionPlan,
    /// Pair 0's hand disconnects at this control step of every episode (its read of that
    /// step).
    pub disconnect_step: Option<u64>,
}

/// A fault specification that does not parse; the message names the item.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FaultSpecError {
    /// An item without `=`.
    #[error("fault spec '{item}': expected KEY=VALUE (timeout, nan, stale, disconnect@step)")]
    NotKeyValue {
        /// The item.
        item: String,
    },
    /// A value that is not what its key takes.
    #[error("fault spec {key}={value}: {problem}")]
    BadValue {
        /// The key.
        key: String,
        /// The value as written.
        value: String,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// A key that names no fault.
    #[error("fault spec: unknown fault '{name}'{}; known: timeout, nan, stale, disconnect@step", suggestion.as_ref().map(|k| format!(" (did you mean '{k}'?)")).unwrap_or_default())]
    Unknown {
        /// The key.
        name: String,
        /// The nearest known key, if one is close.
        suggestion: Option<String>,
    },
}

impl FaultSpec {
    /// Parses `timeout=0.01,nan=0.001,stale=0.01,disconnect@step=900` (any subset; empty:
    /// no faults).
    ///
    /// ```
    /// use nestdex_hardware::inject::FaultSpec;
    ///
    /// let f = FaultSpec::parse("timeout=0.01, disconnect@step=900")?;
    /// assert_eq!(f.rates.timeout, 0.01);
    /// assert_eq!(f.disconnect_step, Some(900));
    /// let e = FaultSpec::parse("timeuot=0.1").unwrap_err().to_string();
    /// assert!(e.contains("did you mean 'timeout'"), "{e}");
    /// # Ok::<(), nestdex_hardware::inject::FaultSpecError>(())
    /// ```
    pub fn parse(spec: &str) -> Result<Self, FaultSpecError> {
        const KNOWN: [&str; 4] = ["timeout", "nan", "stale", "disconnect@step"];
        let mut f = FaultSpec::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let Some((key, value)) = item.split_once('=') else {
                return Err(FaultSpecError::NotKeyValue { item: item.into() });
            };
            let (key, value) = (key.trim(), value.trim());
            let bad = |problem| FaultSpecError::BadValue {
                key: key.into(),
                value: value.into(),
                problem,
            };
            match key {
                "timeout" | "nan" | "stale" => {
                    let p: f64 = value.parse().map_err(|_| bad("not a number"))?;
                    if !(0.0..=1.0).contains(&p) {
                        return Err(bad("a rate must be in [0, 1]"));
                    }
                    match key {
                        "timeout" => f.rates.timeout = p,
                        "nan" => f.rates.nan = p,
                        _ => f.rates.stale = p,
                    }
                }
                "disconnect@step" => {
                    f.disconnect_step = Some(value.parse().map_err(|_| bad("not a step number"))?);
                }
                other => {
                    return Err(FaultSpecError::Unknown {
                        name: other.into(),
                        suggestion: nestdex_core::nearest(other, &KNOWN).map(str::to_string),
                    });
                }
            }
        }
        Ok(f)
    }
}

/// Any [`DeviceFactory`] with a [`FaultSpec`]'s faults injected into every device of every
/// episode, each device drawing its own schedule from the seed, the episode and its place.
pub struct FaultyFactory<F> {
    inner: F,
    spec: FaultSpec,
    seed: u64,
}

impl<F> FaultyFactory<F> {
    /// `inner` with `spec`'s faults; each episode's devices draw them from `seed`.
    pub fn new(inner: F, spec: FaultSpec, seed: u64) -> Self {
        FaultyFactory { inner, spec, seed }
    }

    /// The factory faults are injected into.
    pub fn inner(&self) -> &F {
        &self.inner
    }

    /// The factory faults are injected into, mutably.
    pub fn inner_mut(&mut self) -> &mut F {
        &mut self.inner
    }

    /// `d` with its faults: device `device` (0 leader … 4 camera) of pair `k` in `episode`.
    fn wrap<D>(&self, d: D, episode: u64, k: usize, device: u64) -> Injected<D> {
        let mut plan = self.spec.rates.clone();
        if k == 0 && device == 3 {
            // The copilot reads the hand once before the episode (the guards start from it),
            // then reads and commands it once per step: exchange 2N + 1 is the read of step N.
            plan.disconnect_at = self.spec.disconnect_step.map(|s| 2 * s + 1);
        }
        let seed = self
            .seed
            .wrapping_mul(0x9E37_79B9)
            .wrapping_add(episode * 1000 + k as u64 * 10 + device);
        Injected::new(d, plan, seed)
    }
}

impl<F: DeviceFactory> DeviceFactory for FaultyFactory<F> {
    type Leader = Injected<F::Leader>;
    type Clutch = Injected<F::Clutch>;
    type Arm = Injected<F::Arm>;
    type Hand = Injected<F::Hand>;
    type Camera = Injected<F::Camera>;
    type Error = F::Error;

    fn operator_episode(&mut self, episode: u64) -> Result<OperatorPairs<Self>, Self::Error> {
        let pairs = self.inner.operator_episode(episode)?;
        Ok(pairs
            .into_iter()
            .enumerate()
            .map(|(k, d)| PairDevices {
                leader: self.wrap(d.leader, episode, k, 0),
                clutch: self.wrap(d.clutch, episode, k, 1),
                arm: self.wrap(d.arm, episode, k, 2),
                hand: self.wrap(d.hand, episode, k, 3),
                camera: self.wrap(d.camera, episode, k, 4),
            })
            .collect())
    }

    fn robot_episode(&mut self, episode: u64) -> Result<RobotPairs<Self>, Self::Error> {
        let pairs = self.inner.robot_episode(episode)?;
        Ok(pairs
            .into_iter()
            .enumerate()
            .map(|(k, d)| RobotPair {
                arm: self.wrap(d.arm, episode, k, 2),
                hand: self.wrap(d.hand, episode, k, 3),
                camera: self.wrap(d.camera, episode, k, 4),
            })
            .collect())
    }

    fn arm_limits(&self, pair: usize) -> Vec<(f64, f64)> {
        self.inner.arm_limits(pair)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stub::{LagServo, StubCamera};

    #[test]
    fn rates_are_met_and_the_schedule_is_seeded() {
        let plan = InjectionPlan {
            timeout: 0.01,
            nan: 0.02,
            ..InjectionPlan::default()
        };
        let servo = LagServo::new("hand", vec![0.0; 4], vec![(-1.0, 1.0); 4], 0.5);
        let mut a = Injected::new(servo.clone(), plan.clone(), 3);
        let mut b = Injected::new(servo.clone(), plan.clone(), 3);
        let mut c = Injected::new(servo, plan, 4);
        let mut s = JointState::zeros(4);
        let (mut fa, mut fb, mut fc) = (Vec::new(), Vec::new(), Vec::new());
        let mut poisoned = 0u64;
        for _ in 0..100_000 {
            match DexterousHand::read_state(&mut a, &mut s) {
                Ok(()) => {
                    let finite = s.q.iter().chain(&s.effort).all(|v| v.is_finite());
                    poisoned += u64::from(!finite);
                    fa.push(if finite { 0 } else { 2 });
                }
                Err(e) => {
                    assert_eq!(e.kind(), ErrorKind::Timeout);
                    fa.push(1);
                }
            }
            fb.push(match DexterousHand::read_state(&mut b, &mut s) {
                Ok(()) if s.q.iter().chain(&s.effort).all(|v| v.is_finite()) => 0,
                Ok(()) => 2,
                Err(_) => 1,
            });
            fc.push(u8::from(DexterousHand::read_state(&mut c, &mut s).is_err()));
        }
        let ca = a.counts();
        let n = ca.exchanges as f64;
        assert_eq!(ca.exchanges, 100_000);
        // About 1 % timeouts and 2 % of the remaining readings poisoned (±5 standard
        // deviations); every poisoned reading was counted.
        assert!((ca.timeouts as f64 / n - 0.01).abs() < 5.0 * (0.01 * 0.99 / n).sqrt());
        assert!((ca.nans as f64 / n - 0.0198).abs() < 5.0 * (0.02 * 0.98 / n).sqrt());
        assert_eq!(poisoned, ca.nans);
        // Same seed, same schedule; another seed, another.
        assert_eq!(fa, fb);
        assert_eq!(b.counts(), ca);
        let timeouts_a: Vec<u8> = fa.iter().map(|&v| u8::from(v == 1)).collect();
        assert_ne!(timeouts_a, fc);
    }

    #[test]
    fn a_disconnect_is_permanent_and_stale_frames_keep_the_old_one() {
        let plan = InjectionPlan {
            stale: 1.0,
            ..InjectionPlan::default()
        };
        let mut cam = Injected::new(StubCamera::new(4, 4), plan, 0);
        let mut f = Frame {
            image: nestdex_core::RgbImage {
                width: 0,
                height: 0,
                rgb: Vec::new(),
            },
            timestamp: -1.0,
        };
        cam.read_frame(&mut f).unwrap();
        assert_eq!(f.image.rgb.len(), 48, "the first read fills the frame");
        let before = f.clone();
        cam.read_frame(&mut f).unwrap();
        assert_eq!(f, before);
        assert_eq!(cam.counts().stale, 1);

        let plan = InjectionPlan {
            disconnect_at: Some(2),
            ..InjectionPlan::default()
        };
        let mut hand = Injected::new(
            LagServo::new("hand", vec![0.0; 2], vec![(-1.0, 1.0); 2], 0.5),
            plan,
            0,
        );
        let mut s = JointState::zeros(2);
        assert!(DexterousHand::read_state(&mut hand, &mut s).is_ok());
        assert!(DexterousHand::command(&mut hand, &[0.5, 0.5]).is_ok());
        for _ in 0..5 {
            let e = DexterousHand::read_state(&mut hand, &mut s).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Disconnected);
            assert!(e.to_string().contains("disconnected"), "{e}");
        }
        assert_eq!(hand.counts().disconnected, 5);
        // The device's own errors pass through with their kind.
        let mut arm = Injected::new(
            LagServo::new("arm", vec![0.0; 2], vec![(-1.0, 1.0); 2], 0.5),
            InjectionPlan::default(),
            0,
        );
        assert_eq!(
            FollowerArm::command(&mut arm, &[5.0, 0.0])
                .unwrap_err()
                .kind(),
            ErrorKind::LimitViolation
        );
        assert!(
            InjectionPlan {
                timeout: 1.5,
                ..InjectionPlan::default()
            }
            .validate()
            .is_err()
        );
    }
}
