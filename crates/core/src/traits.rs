//! The small traits through which the crates meet.

use crate::error::{Error, Result, check_len, rows_of};
use crate::state::{ActionChunk, ProprioHistory};
use crate::types::{ExecIndex, SkillId};

/// A borrowed RGB image, 8 bits per channel, row-major `height × width × 3`.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub rgb: &'a [u8],
}

impl<'a> ImageView<'a> {
    /// A view over `rgb`, checking its length.
    pub fn new(width: usize, height: usize, rgb: &'a [u8]) -> Result<Self> {
        if rgb.len() != width * height * 3 {
            return Err(Error::Shape {
                what: "RGB image".into(),
                expected: format!("{height}×{width}×3 = {} bytes", width * height * 3),
                got: rgb.len().to_string(),
            });
        }
        Ok(ImageView { width, height, rgb })
    }

    /// An owned copy.
    pub fn to_owned_image(&self) -> RgbImage {
        RgbImage {
            width: self.width,
            height: self.height,
            rgb: self.rgb.to_vec(),
        }
    }
}

/// An owned RGB image, 8 bits per channel, row-major `height × width × 3`: what a camera
/// fills ([`view`](Self::view) lends it to encoders and selectors as an [`ImageView`]).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub rgb: Vec<u8>,
}

impl RgbImage {
    /// An image of `rgb`, checking its length.
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> Result<Self> {
        ImageView::new(width, height, &rgb)?;
        Ok(RgbImage { width, height, rgb })
    }

    /// A black `width × height` image.
    pub fn black(width: usize, height: usize) -> Self {
        RgbImage {
            width,
            height,
            rgb: vec![0; width * height * 3],
        }
    }

    /// A borrowed view (for [`ImageEncoder::encode`], [`SkillSelector::select`], a policy's
    /// [`Observation`]).
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            width: self.width,
            height: self.height,
            rgb: &self.rgb,
        }
    }

    /// The pixel at column `x`, row `y`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// What a chunk policy sees at one control step.
///
/// An inner (proprioceptive) policy reads only `history`; a visuomotor outer policy also reads
/// `images` (one per camera) and uses the latest history entry as its robot state.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// Proprioceptive states, oldest first (Eq. 4).
    pub history: &'a ProprioHistory,
    /// Camera images, in the policy's camera order; empty for proprioceptive policies.
    pub images: &'a [ImageView<'a>],
    /// The execution index k the chunk is made at (learned policies ignore it; replay of a fixed
    /// command trajectory needs it).
    pub index: ExecIndex,
}

impl<'a> Observation<'a> {
    /// A proprioception-only observation.
    pub fn proprio(history: &'a ProprioHistory) -> Self {
        Observation {
            history,
            images: &[],
            index: ExecIndex(0),
        }
    }

    /// The same observation, made at execution index `index`.
    pub fn at(self, index: ExecIndex) -> Self {
        Observation { index, ..self }
    }
}

/// An action-chunk policy: given an observation at index k, predicts the actions for
/// k + 1 … k + H (Eq. 1).
///
/// Implemented by the transformers, by replay of a fixed command trajectory and by test doubles.
/// `predict` writes into a chunk the caller owns, so a control loop allocates nothing per step.
pub trait ChunkPolicy {
    /// Chunk horizon H.
    fn horizon(&self) -> usize;
    /// Dimension of one action.
    fn action_dim(&self) -> usize;
    /// Writes the chunk for `obs` into `out`, which has shape `horizon() × action_dim()`.
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()>;
    /// Forgets any internal state (called when a new episode or skill starts).
    fn reset(&mut self) {}
    /// Whether the policy is a live command source that must be queried on every control
    /// cycle, not only when the execution index moves forward (an operator's own hand
    /// retargeted onto the robot: it trembles and reacts while the index holds or reverses).
    /// The clutch executor then sends the first row of a chunk predicted at the current index
    /// each cycle. `false` (the default) for learned policies and replays.
    fn live(&self) -> bool {
        false
    }
}

impl<P: ChunkPolicy + ?Sized> ChunkPolicy for &mut P {
    fn horizon(&self) -> usize {
        (**self).horizon()
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        (**self).predict(obs, out)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn live(&self) -> bool {
        (**self).live()
    }
}

impl<P: ChunkPolicy + ?Sized> ChunkPolicy for Box<P> {
    fn horizon(&self) -> usize {
        (**self).horizon()
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn predict(&mut self, obs: &Observation<'_>, out: &mut ActionChunk) -> Result<()> {
        (**self).predict(obs, out)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn live(&self) -> bool {
        (**self).live()
    }
}

/// Turns overlapping chunks into one command per execution index.
///
/// Protocol: a chunk added while the ensembler's next index is k + 1 is the chunk made at k (its
/// row 0 is the prediction for k + 1); [`next`](Self::next) writes the command for k + 1 and
/// advances to k + 2. [`clear`](Self::clear) drops every stored prediction (used on reversal).
pub trait Ensembler {
    /// Action dimension.
    fn dim(&self) -> usize;
    /// Adds a chunk made at the current index.
    fn add(&mut self, chunk: &ActionChunk) -> Result<()>;
    /// Writes the command for the next index into `out` and advances. Errors when no stored
    /// prediction covers that index.
    fn next(&mut self, out: &mut [f64]) -> Result<()>;
    /// Drops every stored prediction.
    fn clear(&mut self);
    /// True when no stored prediction covers the next index.
    fn is_empty(&self) -> bool;
}

impl<E: Ensembler + ?Sized> Ensembler for Box<E> {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn add(&mut self, chunk: &ActionChunk) -> Result<()> {
        (**self).add(chunk)
    }
    fn next(&mut self, out: &mut [f64]) -> Result<()> {
        (**self).next(out)
    }
    fn clear(&mut self) {
        (**self).clear()
    }
    fn is_empty(&self) -> bool {
        (**self).is_empty()
    }
}

impl<E: Ensembler + ?Sized> Ensembler for &mut E {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn add(&mut self, chunk: &ActionChunk) -> Result<()> {
        (**self).add(chunk)
    }
    fn next(&mut self, out: &mut [f64]) -> Result<()> {
        (**self).next(out)
    }
    fn clear(&mut self) {
        (**self).clear()
    }
    fn is_empty(&self) -> bool {
        (**self).is_empty()
    }
}

/// Maps a hand command to a (usually lower-dimensional) action the outer policy predicts, and
/// back. The H-VAE implements it (encode = posterior mean); [`IdentityCodec`] is the "no H-VAE"
/// ablation.
pub trait ActionCodec {
    /// Dimension of a hand command.
    fn command_dim(&self) -> usize;
    /// Dimension of a latent action.
    fn latent_dim(&self) -> usize;
    /// Encodes one hand command into `latent`.
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()>;
    /// Decodes one latent action into a full hand command.
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()>;
    /// Encodes many commands at once: `commands` holds n rows of [`command_dim`](Self::command_dim)
    /// values, `latents` n rows of [`latent_dim`](Self::latent_dim). The default encodes row by
    /// row; a codec that runs a network (the H-VAE) overrides it with one batched pass.
    fn encode_rows(&self, commands: &[f64], latents: &mut [f64]) -> Result<()> {
        let (d, k) = (self.command_dim(), self.latent_dim());
        let n = rows_of("hand commands", commands, d)?;
        check_len("latent rows output", latents, n * k)?;
        for (c, l) in commands.chunks_exact(d).zip(latents.chunks_exact_mut(k)) {
            self.encode(c, l)?;
        }
        Ok(())
    }
    /// Decodes many latents at once (n rows each way, as [`encode_rows`](Self::encode_rows)).
    fn decode_rows(&self, latents: &[f64], commands: &mut [f64]) -> Result<()> {
        let (d, k) = (self.command_dim(), self.latent_dim());
        let n = rows_of("hand latents", latents, k)?;
        check_len("command rows output", commands, n * d)?;
        for (l, c) in latents.chunks_exact(k).zip(commands.chunks_exact_mut(d)) {
            self.decode(l, c)?;
        }
        Ok(())
    }
}

impl<C: ActionCodec + ?Sized> ActionCodec for Box<C> {
    fn command_dim(&self) -> usize {
        (**self).command_dim()
    }
    fn latent_dim(&self) -> usize {
        (**self).latent_dim()
    }
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()> {
        (**self).encode(command, latent)
    }
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()> {
        (**self).decode(latent, command)
    }
    fn encode_rows(&self, commands: &[f64], latents: &mut [f64]) -> Result<()> {
        (**self).encode_rows(commands, latents)
    }
    fn decode_rows(&self, latents: &[f64], commands: &mut [f64]) -> Result<()> {
        (**self).decode_rows(latents, commands)
    }
}

impl<C: ActionCodec + ?Sized> ActionCodec for &C {
    fn command_dim(&self) -> usize {
        (**self).command_dim()
    }
    fn latent_dim(&self) -> usize {
        (**self).latent_dim()
    }
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()> {
        (**self).encode(command, latent)
    }
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()> {
        (**self).decode(latent, command)
    }
    fn encode_rows(&self, commands: &[f64], latents: &mut [f64]) -> Result<()> {
        (**self).encode_rows(commands, latents)
    }
    fn decode_rows(&self, latents: &[f64], commands: &mut [f64]) -> Result<()> {
        (**self).decode_rows(latents, commands)
    }
}

impl<C: ActionCodec + ?Sized> ActionCodec for &mut C {
    fn command_dim(&self) -> usize {
        (**self).command_dim()
    }
    fn latent_dim(&self) -> usize {
        (**self).latent_dim()
    }
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()> {
        (**self).encode(command, latent)
    }
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()> {
        (**self).decode(latent, command)
    }
    fn encode_rows(&self, commands: &[f64], latents: &mut [f64]) -> Result<()> {
        (**self).encode_rows(commands, latents)
    }
    fn decode_rows(&self, latents: &[f64], commands: &mut [f64]) -> Result<()> {
        (**self).decode_rows(latents, commands)
    }
}

/// The identity [`ActionCodec`]: latent = command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IdentityCodec {
    dim: usize,
}

impl IdentityCodec {
    /// An identity codec for `dim`-D commands.
    pub fn new(dim: usize) -> Self {
        IdentityCodec { dim }
    }
}

impl ActionCodec for IdentityCodec {
    fn command_dim(&self) -> usize {
        self.dim
    }
    fn latent_dim(&self) -> usize {
        self.dim
    }
    fn encode(&self, command: &[f64], latent: &mut [f64]) -> Result<()> {
        check_len("hand command", command, self.dim)?;
        check_len("latent output", latent, self.dim)?;
        latent.copy_from_slice(command);
        Ok(())
    }
    fn decode(&self, latent: &[f64], command: &mut [f64]) -> Result<()> {
        check_len("latent action", latent, self.dim)?;
        check_len("hand command output", command, self.dim)?;
        command.copy_from_slice(latent);
        Ok(())
    }
}

/// Picks one skill from a numbered list of skill descriptions, given the wrist image.
///
/// Called at start-up and whenever the active skill is fully reversed to index 0.
pub trait SkillSelector {
    /// Returns the index into `descriptions` of the chosen skill. Never a silent default: an
    /// unusable answer is an error.
    fn select(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId>;
}

impl<S: SkillSelector + ?Sized> SkillSelector for &mut S {
    fn select(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
        (**self).select(image, descriptions)
    }
}

impl<S: SkillSelector + ?Sized> SkillSelector for Box<S> {
    fn select(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
        (**self).select(image, descriptions)
    }
}

/// Non-blocking skill selection, as the control loop uses it: [`begin`](Self::begin) a request
/// with the current wrist image, then [`poll`](Self::poll) once per control cycle until it
/// answers. A selector that talks to a slow server (a vision-language model) runs the request
/// on another thread behind this trait, so the 100 Hz loop never waits for it.
pub trait SelectionService {
    /// Starts a selection. Starting while one is pending replaces it (the old answer is
    /// discarded).
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<()>;
    /// [`begin`](Self::begin) for arm–hand pair `pair` (the control loop starts every
    /// request this way; the answer still comes through [`poll`](Self::poll)). The default
    /// ignores the pair: a selector that answers per pair, or that reports its selections to
    /// someone who watches a pair, overrides it.
    fn begin_for(
        &mut self,
        pair: usize,
        image: &ImageView<'_>,
        descriptions: &[&str],
    ) -> Result<()> {
        let _ = pair;
        self.begin(image, descriptions)
    }
    /// `Ok(None)` while the answer is pending, `Ok(Some(id))` once (the request is then done),
    /// or the error that ended the request. Polling with no request started is a
    /// [`Error::State`] error.
    fn poll(&mut self) -> Result<Option<SkillId>>;
}

impl<S: SelectionService + ?Sized> SelectionService for Box<S> {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<()> {
        (**self).begin(image, descriptions)
    }
    fn begin_for(
        &mut self,
        pair: usize,
        image: &ImageView<'_>,
        descriptions: &[&str],
    ) -> Result<()> {
        (**self).begin_for(pair, image, descriptions)
    }
    fn poll(&mut self) -> Result<Option<SkillId>> {
        (**self).poll()
    }
}

impl<S: SelectionService + ?Sized> SelectionService for &mut S {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<()> {
        (**self).begin(image, descriptions)
    }
    fn begin_for(
        &mut self,
        pair: usize,
        image: &ImageView<'_>,
        descriptions: &[&str],
    ) -> Result<()> {
        (**self).begin_for(pair, image, descriptions)
    }
    fn poll(&mut self) -> Result<Option<SkillId>> {
        (**self).poll()
    }
}

/// A [`SkillSelector`] used as a [`SelectionService`] that answers within `begin` (for fast,
/// local selectors: scripted, prototype).
#[derive(Debug, Default)]
pub struct Blocking<S> {
    /// The wrapped selector.
    pub selector: S,
    answer: Option<Result<SkillId>>,
}

impl<S> Blocking<S> {
    /// Wraps `selector`.
    pub fn new(selector: S) -> Self {
        Blocking {
            selector,
            answer: None,
        }
    }
}

impl<S: SkillSelector> SelectionService for Blocking<S> {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<()> {
        self.answer = Some(self.selector.select(image, descriptions));
        Ok(())
    }

    fn poll(&mut self) -> Result<Option<SkillId>> {
        match self.answer.take() {
            Some(answer) => answer.map(Some),
            None => Err(Error::State(
                "skill selection polled with no request started".into(),
            )),
        }
    }
}

/// Embedding tokens of one image: `count × dim` values, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Tokens {
    /// Number of tokens.
    pub count: usize,
    /// Dimension of one token.
    pub dim: usize,
    /// `count · dim` values.
    pub data: Vec<f32>,
}

/// Image → embedding tokens.
pub trait ImageEncoder {
    /// Number of tokens per image.
    fn token_count(&self) -> usize;
    /// Dimension of one token.
    fn token_dim(&self) -> usize;
    /// Embeds one image.
    fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens>;
}

impl<E: ImageEncoder + ?Sized> ImageEncoder for &mut E {
    fn token_count(&self) -> usize {
        (**self).token_count()
    }
    fn token_dim(&self) -> usize {
        (**self).token_dim()
    }
    fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
        (**self).encode(image)
    }
}

impl<E: ImageEncoder + ?Sized> ImageEncoder for Box<E> {
    fn token_count(&self) -> usize {
        (**self).token_count()
    }
    fn token_dim(&self) -> usize {
        (**self).token_dim()
    }
    fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
        (**self).encode(image)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Answers the last description's index and counts its calls.
    struct Last(usize);

    impl SkillSelector for Last {
        fn select(&mut self, _image: &ImageView<'_>, d: &[&str]) -> Result<SkillId> {
            self.0 += 1;
            Ok(SkillId(d.len() - 1))
        }
    }

    /// One token per image: its mean pixel value.
    struct Mean;

    impl ImageEncoder for Mean {
        fn token_count(&self) -> usize {
            1
        }
        fn token_dim(&self) -> usize {
            1
        }
        fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
            let sum: f32 = image.rgb.iter().map(|&v| f32::from(v)).sum();
            Ok(Tokens {
                count: 1,
                dim: 1,
                data: vec![sum / image.rgb.len() as f32],
            })
        }
    }

    fn pick(s: &mut impl SkillSelector) -> SkillId {
        let img = ImageView {
            width: 1,
            height: 1,
            rgb: &[10, 20, 30],
        };
        s.select(&img, &["a", "b", "c"]).unwrap()
    }

    fn embed(e: &mut impl ImageEncoder) -> f32 {
        let img = ImageView {
            width: 1,
            height: 1,
            rgb: &[10, 20, 30],
        };
        e.encode(&img).unwrap().data[0]
    }

    fn decode(c: &impl ActionCodec) -> Vec<f64> {
        let mut out = vec![0.0; c.command_dim()];
        c.decode(&[1.0, 2.0], &mut out).unwrap();
        out
    }

    #[test]
    fn lent_and_boxed_seams_forward_to_the_value() {
        let mut s = Last(0);
        assert_eq!(pick(&mut &mut s), SkillId(2));
        let mut boxed: Box<dyn SkillSelector> = Box::new(Last(0));
        assert_eq!(pick(&mut boxed), SkillId(2));
        assert_eq!(s.0, 1, "the lent selector was the one called");
        let mut e = Mean;
        assert_eq!(embed(&mut &mut e), 20.0);
        let mut b: Box<dyn ImageEncoder> = Box::new(Mean);
        assert_eq!(
            (embed(&mut b), b.token_count(), b.token_dim()),
            (20.0, 1, 1)
        );
        let c = IdentityCodec::new(2);
        assert_eq!(decode(&&c), vec![1.0, 2.0]);
        assert_eq!(decode(&&mut IdentityCodec::new(2)), vec![1.0, 2.0]);
        let mut svc = Blocking::new(Last(0));
        let img = ImageView {
            width: 1,
            height: 1,
            rgb: &[0, 0, 0],
        };
        let lent: &mut dyn SelectionService = &mut svc;
        let mut lent = lent;
        (&mut lent).begin(&img, &["x", "y"]).unwrap();
        assert_eq!((&mut lent).poll().unwrap(), Some(SkillId(1)));
    }

    #[test]
    fn identity_codec_round_trips_and_checks_lengths() {
        let c = IdentityCodec::new(3);
        let mut z = [0.0; 3];
        c.encode(&[1.0, 2.0, 3.0], &mut z).unwrap();
        let mut back = [0.0; 3];
        c.decode(&z, &mut back).unwrap();
        assert_eq!(back, [1.0, 2.0, 3.0]);
        assert!(c.encode(&[1.0], &mut z).is_err());
    }

    #[test]
    fn image_view_checks_length() {
        let px = vec![0u8; 4 * 2 * 3];
        assert!(ImageView::new(4, 2, &px).is_ok());
        let e = ImageView::new(4, 3, &px).unwrap_err().to_string();
        assert!(e.contains("36 bytes"), "{e}");
    }
}
