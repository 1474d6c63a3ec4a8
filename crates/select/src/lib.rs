//! # nestdex-select
//!
//! Skill selectors for NestDex (Section 4.2, "Vision-language policy selection"): at start-up
//! and whenever the operator fully reverses the active skill, a selector picks the next inner
//! policy from a numbered list of skill descriptions, given the wrist image. All selectors
//! implement [`nestdex_core::SkillSelector`] and choose from a [`SkillsManifest`].
//!
//! * [`ScriptedSelector`]: a fixed sequence of choices, for tests and simulated tasks;
//! * [`PrototypeSelector`]: the nearest labelled example embedding (cosine similarity of pooled
//!   image tokens from any [`nestdex_core::ImageEncoder`]), offline, no server;
//! * `VlmSelector` (the `vlm` feature): a vision-language model over HTTP (OpenAI-compatible
//!   chat completions as served by vLLM or llama.cpp, or Ollama's native API), configured by a
//!   [`VlmConfig`], with strict answer parsing and retries (module [`vlm`] tells how to run a
//!   server).
//!
//! [`BackgroundSelector`] runs any of them on a worker thread behind the non-blocking
//! [`nestdex_core::SelectionService`], so the 100 Hz control loop never waits for a server;
//! [`nestdex_core::Blocking`] is the in-line alternative for fast local selectors.
//!
//! ```
//! use nestdex_core::{ImageView, SkillId, SkillSelector};
//! use nestdex_select::ScriptedSelector;
//!
//! let mut sel = ScriptedSelector::new(vec![SkillId(1), SkillId(0)]);
//! let px = vec![0u8; 4 * 4 * 3];
//! let img = ImageView::new(4, 4, &px)?;
//! let skills = ["grasp the bottle", "press the button"];
//! assert_eq!(sel.select(&img, &skills)?, SkillId(1));
//! assert_eq!(sel.select(&img, &skills)?, SkillId(0));
//! assert!(sel.select(&img, &skills).is_err()); // never a silent default
//! # Ok::<(), nestdex_core::Error>(())
//! ```

pub mod background;
pub mod vlm;

pub use background::BackgroundSelector;
#[cfg(feature = "vlm")]
pub use vlm::VlmSelector;
pub use vlm::{
    MAX_PNG_PIXELS, VlmConfig, VlmProtocol, build_prompt, decode_png_rgb, encode_png_rgb,
    parse_choice, read_png_rgb,
};

use std::path::{Path, PathBuf};

use nestdex_core::{Error, ImageEncoder, ImageView, Result, SkillId, SkillSelector, Tokens};
use serde::{Deserialize, Serialize};

/// One skill of a manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillEntry {
    /// Short name (`grasp`).
    pub name: String,
    /// The description a selector sees.
    pub description: String,
    /// The inner policy's checkpoint directory (relative to the manifest file).
    pub checkpoint: PathBuf,
}

/// The skills a selector chooses from, in [`SkillId`] order. JSON or YAML:
///
/// ```yaml
/// skills:
///   - name: grasp
///     description: close the hand around the object in front of the palm
///     checkpoint: policies/grasp
///   - name: press
///     description: press the button with the index finger
///     checkpoint: policies/press
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkillsManifest {
    /// The skills.
    pub skills: Vec<SkillEntry>,
}

impl SkillsManifest {
    /// Reads a manifest (`.json`, or YAML otherwise) and resolves checkpoints against its folder.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        let first = text.trim_start().chars().next();
        if first == Some('[') || (first == Some('-') && !text.trim_start().starts_with("---")) {
            return Err(Error::Config(format!(
                "{}: the manifest is a bare list of skills; write it as a map with one key, `skills`: {{\"skills\": [{{\"name\": …, \"description\": …, \"checkpoint\": …}}]}}",
                path.display()
            )));
        }
        let mut m: SkillsManifest = if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| {
                Error::Config(format!(
                    "{}: {}",
                    path.display(),
                    nestdex_core::suggest_field(&e.to_string())
                ))
            })?
        } else {
            serde_saphyr::from_str(&text).map_err(|e| {
                Error::Config(format!(
                    "{}: {}",
                    path.display(),
                    nestdex_core::suggest_field(&e.to_string().replace('\n', " "))
                ))
            })?
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        for s in &mut m.skills {
            if s.checkpoint.is_relative() {
                s.checkpoint = dir.join(&s.checkpoint);
            }
        }
        m.validate()
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))?;
        Ok(m)
    }

    /// Checks for an empty list, empty or repeated names.
    pub fn validate(&self) -> Result<()> {
        if self.skills.is_empty() {
            return Err(Error::Config("the skills manifest lists no skill".into()));
        }
        for (i, s) in self.skills.iter().enumerate() {
            if s.name.trim().is_empty() {
                return Err(Error::Config(format!("skill {i} has an empty name")));
            }
            if self.skills[..i].iter().any(|o| o.name == s.name) {
                return Err(Error::Config(format!("skill '{}' is listed twice", s.name)));
            }
        }
        Ok(())
    }

    /// The id of the skill called `name`.
    pub fn id(&self, name: &str) -> Result<SkillId> {
        self.skills
            .iter()
            .position(|s| s.name == name)
            .map(SkillId)
            .ok_or_else(|| {
                let listed: Vec<&str> = self.skills.iter().map(|s| s.name.as_str()).collect();
                Error::Config(format!(
                    "no skill '{name}' in the manifest (it lists: {})",
                    listed.join(", ")
                ))
            })
    }

    /// The descriptions, in id order (what a selector is shown).
    pub fn descriptions(&self) -> Vec<&str> {
        self.skills.iter().map(|s| s.description.as_str()).collect()
    }
}

fn check_id(id: SkillId, n: usize, who: &str) -> Result<SkillId> {
    if id.0 < n {
        Ok(id)
    } else {
        Err(Error::State(format!(
            "{who} chose skill {id}, but only {n} skills are listed"
        )))
    }
}

/// A fixed sequence of choices; running out is an error, never a silent default.
#[derive(Clone, Debug)]
pub struct ScriptedSelector {
    choices: Vec<SkillId>,
    next: usize,
}

impl ScriptedSelector {
    /// A selector answering `choices` in order.
    pub fn new(choices: Vec<SkillId>) -> Self {
        ScriptedSelector { choices, next: 0 }
    }

    /// How many choices were made.
    pub fn made(&self) -> usize {
        self.next
    }
}

impl SkillSelector for ScriptedSelector {
    fn select(&mut self, _image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
        let Some(&id) = self.choices.get(self.next) else {
            return Err(Error::State(format!(
                "scripted selector: all {} scripted choices are used",
                self.choices.len()
            )));
        };
        self.next += 1;
        check_id(id, descriptions.len(), "scripted selector")
    }
}

/// Nearest labelled example: each skill has example embeddings (mean-pooled image tokens); the
/// query image's embedding is compared by cosine similarity and the closest example's skill wins.
#[derive(Clone, Debug)]
pub struct PrototypeSelector<E> {
    encoder: E,
    examples: Vec<(SkillId, Vec<f32>)>,
}

impl<E: ImageEncoder> PrototypeSelector<E> {
    /// A selector with no examples yet.
    pub fn new(encoder: E) -> Self {
        PrototypeSelector {
            encoder,
            examples: Vec::new(),
        }
    }

    /// Mean-pooled, unit-length embedding of an image.
    pub fn embed(&mut self, image: &ImageView<'_>) -> Result<Vec<f32>> {
        let t = self.encoder.encode(image)?;
        if t.count == 0 || t.dim == 0 {
            return Err(Error::Insufficient(
                "the image encoder returned no tokens".into(),
            ));
        }
        let mut v = vec![0f32; t.dim];
        for row in t.data.chunks_exact(t.dim) {
            for (a, b) in v.iter_mut().zip(row) {
                *a += b;
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(Error::State("image embedding is zero or not finite".into()));
        }
        v.iter_mut().for_each(|x| *x /= norm);
        Ok(v)
    }

    /// Adds a labelled example image for `skill`.
    pub fn add_example(&mut self, skill: SkillId, image: &ImageView<'_>) -> Result<()> {
        let e = self.embed(image)?;
        self.examples.push((skill, e));
        Ok(())
    }

    /// Number of labelled examples.
    pub fn examples(&self) -> usize {
        self.examples.len()
    }
}

impl<E: ImageEncoder> SkillSelector for PrototypeSelector<E> {
    fn select(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
        if self.examples.is_empty() {
            return Err(Error::State(
                "prototype selector has no labelled examples".into(),
            ));
        }
        let q = self.embed(image)?;
        let mut best = (f32::NEG_INFINITY, SkillId(0));
        for (id, e) in &self.examples {
            if id.0 >= descriptions.len() {
                continue;
            }
            let s: f32 = q.iter().zip(e).map(|(a, b)| a * b).sum();
            if s > best.0 {
                best = (s, *id);
            }
        }
        if best.0 == f32::NEG_INFINITY {
            return Err(Error::State(
                "no labelled example belongs to the listed skills".into(),
            ));
        }
        check_id(best.1, descriptions.len(), "prototype selector")
    }
}

/// A thumbnail image encoder for the prototype selector: the image average-pooled to 8 × 8
/// RGB cells, centred and scaled to unit length, as one 192-D token (nothing to train).
#[derive(Clone, Copy, Debug, Default)]
pub struct Thumbnail;

/// Cells per side of [`Thumbnail`].
const THUMB: usize = 8;

impl ImageEncoder for Thumbnail {
    fn token_count(&self) -> usize {
        1
    }
    fn token_dim(&self) -> usize {
        THUMB * THUMB * 3
    }
    fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
        let mut sum = vec![0f64; THUMB * THUMB * 3];
        let mut count = vec![0f64; THUMB * THUMB];
        for y in 0..image.height {
            let cy = y * THUMB / image.height;
            for x in 0..image.width {
                let cx = x * THUMB / image.width;
                let c = cy * THUMB + cx;
                let p = (y * image.width + x) * 3;
                for ch in 0..3 {
                    sum[c * 3 + ch] += f64::from(image.rgb[p + ch]);
                }
                count[c] += 1.0;
            }
        }
        for (i, v) in sum.iter_mut().enumerate() {
            *v /= count[i / 3].max(1.0);
        }
        let mean = sum.iter().sum::<f64>() / sum.len() as f64;
        let norm = sum
            .iter()
            .map(|v| (v - mean).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-9);
        Ok(Tokens {
            count: 1,
            dim: sum.len(),
            data: sum.iter().map(|v| ((v - mean) / norm) as f32).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn thumbnails_tell_left_from_right() {
        use super::*;
        let half = |left: bool| -> Vec<u8> {
            let mut v = vec![0u8; 16 * 16 * 3];
            for y in 0..16 {
                for x in 0..16 {
                    if (x < 8) == left {
                        v[(y * 16 + x) * 3] = 255;
                    }
                }
            }
            v
        };
        let (a, b) = (half(true), half(false));
        let mut enc = Thumbnail;
        let ta = enc.encode(&ImageView::new(16, 16, &a).unwrap()).unwrap();
        let tb = enc.encode(&ImageView::new(16, 16, &b).unwrap()).unwrap();
        let dot = |x: &Tokens, y: &Tokens| -> f32 {
            x.data.iter().zip(&y.data).map(|(p, q)| p * q).sum()
        };
        assert!((dot(&ta, &ta) - 1.0).abs() < 1e-5);
        // Red on the left vs red on the right: after centring, the red cells are
        // anti-correlated and outweigh the shared (dark) green and blue cells.
        assert!(dot(&ta, &tb) < -0.1, "{}", dot(&ta, &tb));
    }

    #[test]
    fn thumbnails_are_unit_length_cell_means() {
        use super::*;
        // 16 × 16: left half black, right half white; each 2 × 2 block is one cell.
        let rgb: Vec<u8> = (0..16 * 16)
            .flat_map(|i| if i % 16 < 8 { [0u8; 3] } else { [255u8; 3] })
            .collect();
        let t = Thumbnail
            .encode(&ImageView::new(16, 16, &rgb).unwrap())
            .unwrap();
        assert_eq!((t.count, t.dim, t.data.len()), (1, 192, 192));
        let norm: f32 = t.data.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "{norm}");
        // Centred: black cells negative, white cells positive, all of one magnitude.
        let (black, white) = (t.data[0], t.data[(8 - 1) * 3]);
        assert!(black < 0.0 && white > 0.0 && (black + white).abs() < 1e-6);
    }

    use super::*;
    use nestdex_core::Tokens;

    /// Encodes an image as its mean colour, 3 tokens of 1 value each (R, G, B) → 1 × 3.
    struct MeanColour;
    impl ImageEncoder for MeanColour {
        fn token_count(&self) -> usize {
            1
        }
        fn token_dim(&self) -> usize {
            3
        }
        fn encode(&mut self, image: &ImageView<'_>) -> Result<Tokens> {
            let mut m = [0f32; 3];
            for px in image.rgb.chunks_exact(3) {
                for c in 0..3 {
                    m[c] += px[c] as f32 + 1.0;
                }
            }
            Ok(Tokens {
                count: 1,
                dim: 3,
                data: m.to_vec(),
            })
        }
    }

    fn solid(c: [u8; 3]) -> Vec<u8> {
        c.iter().copied().cycle().take(4 * 4 * 3).collect()
    }

    #[test]
    fn prototype_picks_the_nearest_labelled_example() {
        let mut sel = PrototypeSelector::new(MeanColour);
        let skills = ["grasp the red thing", "press the blue thing"];
        let (red, blue) = (solid([200, 20, 20]), solid([20, 20, 200]));
        assert!(
            sel.select(&ImageView::new(4, 4, &red).unwrap(), &skills)
                .is_err()
        );
        sel.add_example(SkillId(0), &ImageView::new(4, 4, &red).unwrap())
            .unwrap();
        sel.add_example(SkillId(1), &ImageView::new(4, 4, &blue).unwrap())
            .unwrap();
        let reddish = solid([180, 60, 40]);
        let bluish = solid([40, 70, 170]);
        assert_eq!(
            sel.select(&ImageView::new(4, 4, &reddish).unwrap(), &skills)
                .unwrap(),
            SkillId(0)
        );
        assert_eq!(
            sel.select(&ImageView::new(4, 4, &bluish).unwrap(), &skills)
                .unwrap(),
            SkillId(1)
        );
        assert_eq!(sel.examples(), 2);
    }

    #[test]
    fn scripted_choices_are_checked_against_the_list() {
        let px = solid([0, 0, 0]);
        let img = ImageView::new(4, 4, &px).unwrap();
        let mut sel = ScriptedSelector::new(vec![SkillId(3)]);
        let e = sel.select(&img, &["a", "b"]).unwrap_err().to_string();
        assert!(e.contains("only 2 skills"), "{e}");
    }

    #[test]
    fn manifest_loads_yaml_and_json_and_resolves_paths() {
        let dir = std::env::temp_dir().join(format!("nestdex-select-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let y = dir.join("skills.yml");
        std::fs::write(&y, "skills:\n  - name: grasp\n    description: close the hand\n    checkpoint: p/grasp\n  - name: press\n    description: press a button\n    checkpoint: /abs/press\n").unwrap();
        let m = SkillsManifest::load(&y).unwrap();
        assert_eq!(m.id("press").unwrap(), SkillId(1));
        assert_eq!(m.skills[0].checkpoint, dir.join("p/grasp"));
        assert_eq!(m.skills[1].checkpoint, PathBuf::from("/abs/press"));
        assert_eq!(m.descriptions(), vec!["close the hand", "press a button"]);
        assert!(m.id("pinch").unwrap_err().to_string().contains("'pinch'"));
        let j = dir.join("skills.json");
        std::fs::write(&j, serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(SkillsManifest::load(&j).unwrap().skills.len(), 2);
        std::fs::write(&y, "skills:\n  - name: a\n    description: x\n    checkpoint: p\n  - name: a\n    description: y\n    checkpoint: q\n").unwrap();
        assert!(
            SkillsManifest::load(&y)
                .unwrap_err()
                .to_string()
                .contains("listed twice")
        );
        std::fs::write(&y, "skills:\n  - name: a\n    descr: x\n").unwrap();
        assert!(
            SkillsManifest::load(&y)
                .unwrap_err()
                .to_string()
                .contains("skills.yml")
        );
        // A misspelt key names the nearest known one, in YAML and in JSON.
        std::fs::write(
            &y,
            "skills:\n  - name: a\n    description: x\n    checkpiont: p\n",
        )
        .unwrap();
        let e = SkillsManifest::load(&y).unwrap_err().to_string();
        assert!(
            e.contains("checkpiont") && e.contains("did you mean `checkpoint`"),
            "{e}"
        );
        std::fs::write(&j, r#"{"skils": []}"#).unwrap();
        let e = SkillsManifest::load(&j).unwrap_err().to_string();
        assert!(e.contains("did you mean `skills`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
