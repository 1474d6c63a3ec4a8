//! DINOv3 against PyTorch: the tiny random `DINOv3ViTModel`s of `fixtures/dinov3_tiny` (made by
//! its `make_fixture.py` with `transformers`) and the features PyTorch computed for them; the
//! loader's errors; and the embedding cache on a small dataset.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use nestdex_core::{ImageEncoder, ImageView, Tokens};
use nestdex_data::{CameraDescription, CameraFrames, Dataset, DatasetDescription, Episode, Signal};
use nestdex_vision::{
    CacheStatus, CacheableEncoder, Dinov3Config, Dinov3Encoder, Dinov3Vit, EmbeddingCache,
    Preprocess, TokenSelection, cache_path, read_png,
};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/dinov3_tiny")
        .join(rel)
}

fn expected() -> HashMap<String, Tensor> {
    candle_core::safetensors::load(fixture("expected.safetensors"), &Device::Cpu).unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nestdex-vision-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a.to_dtype(DType::F32).unwrap() - b.to_dtype(DType::F32).unwrap())
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

fn load(dir: &str) -> Dinov3Vit {
    Dinov3Vit::load(fixture(dir), &Device::Cpu, DType::F32).unwrap()
}

#[test]
fn plain_model_reproduces_pytorch_features() {
    let e = expected();
    let m = load("plain");
    assert!(m.unused_tensors().is_empty(), "{:?}", m.unused_tensors());
    let c = m.config();
    assert_eq!(
        (c.hidden_size, c.num_register_tokens, c.key_bias),
        (24, 4, false)
    );
    let out = m.forward(&e["pixel_values_64"]).unwrap();
    let want = &e["plain/hidden_64"];
    let diff = max_abs_diff(&out.hidden, want);
    eprintln!("plain, 64×64 pixel values: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-4, "max |Δ| = {diff}");
    // The features are far from trivial: the tolerance is small against their spread.
    let spread = want
        .abs()
        .unwrap()
        .max_keepdim(2)
        .unwrap()
        .mean_all()
        .unwrap();
    assert!(spread.to_scalar::<f32>().unwrap() > 0.5);
    assert_eq!(out.cls.dims(), &[1, 24]);
    assert_eq!(out.registers.dims(), &[1, 4, 24]);
    assert_eq!(out.patches.dims(), &[1, 16, 24]);
    let cls_want = want.get(0).unwrap().get(0).unwrap();
    assert!(max_abs_diff(&out.cls.get(0).unwrap(), &cls_want) < 1e-4);
}

#[test]
fn gated_bf16_model_reproduces_pytorch_features() {
    // SwiGLU-style MLP, no q/v/MLP biases, a key bias, other eps and rope_theta, bf16 on disk.
    let e = expected();
    let m = load("gated");
    let c = m.config();
    assert!(c.use_gated_mlp && !c.query_bias && c.key_bias && !c.mlp_bias);
    assert!(m.unused_tensors().is_empty(), "{:?}", m.unused_tensors());
    let out = m.forward(&e["pixel_values_64"]).unwrap();
    let diff = max_abs_diff(&out.hidden, &e["gated/hidden_64"]);
    eprintln!("gated bf16, 64×64 pixel values: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-4, "max |Δ| = {diff}");
    // Changing rope_theta (a hyper-parameter read from config.json) is visible.
    let dir = tmp("gated-eps");
    copy_dir(&fixture("gated"), &dir);
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    std::fs::write(
        dir.join("config.json"),
        cfg.replace("\"rope_theta\": 50.0", "\"rope_theta\": 100.0"),
    )
    .unwrap();
    let m2 = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32).unwrap();
    let out2 = m2.forward(&e["pixel_values_64"]).unwrap();
    assert!(max_abs_diff(&out2.hidden, &e["gated/hidden_64"]) > 1e-3);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn preprocessing_matches_the_transformers_processor() {
    let e = expected();
    let img = read_png(fixture("image.png")).unwrap();
    assert_eq!((img.width, img.height), (120, 90));
    // 120×90 → 64×64 shrinks (antialiased filter); the processor's values to 1e-5.
    let p = Preprocess::new(64, 64);
    let px = p
        .to_tensor(&[img.view()], &Device::Cpu, DType::F32)
        .unwrap();
    let diff = max_abs_diff(&px, &e["pixel_values_64"]);
    eprintln!("pixels 64×64: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-5, "64×64: max |Δ| = {diff}");
    // 120×90 → 256×256 enlarges (plain bilinear, half-pixel centres); rows 0, 100, 255.
    let p = Preprocess::default();
    let px = p
        .to_tensor(&[img.view()], &Device::Cpu, DType::F32)
        .unwrap();
    let rows = px
        .get(0)
        .unwrap()
        .index_select(&Tensor::new(&[0u32, 100, 255], &Device::Cpu).unwrap(), 1)
        .unwrap();
    let diff = max_abs_diff(&rows, &e["pixel_values_256_rows"]);
    eprintln!("pixels 256×256 rows: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-5, "256×256: max |Δ| = {diff}");
}

#[test]
fn encoder_end_to_end_at_256_and_non_square() {
    let e = expected();
    let img = read_png(fixture("image.png")).unwrap();
    let enc = Dinov3Encoder::new(load("plain"))
        .unwrap()
        .with_selection(TokenSelection::All);
    assert_eq!((enc.token_count(), enc.token_dim()), (261, 24));
    let out = enc.features(&[img.view()]).unwrap();
    let diff = max_abs_diff(&out.hidden, &e["plain/hidden_256"]);
    eprintln!("end to end 256×256: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-4, "256×256: max |Δ| = {diff}");
    assert_eq!(out.grid, (16, 16));
    // A 3 × 5 patch grid: the rotary coordinates are normalised per axis.
    let enc = enc.with_preprocess(Preprocess::new(48, 80)).unwrap();
    let out = enc.features(&[img.view()]).unwrap();
    let diff = max_abs_diff(&out.hidden, &e["plain/hidden_48x80"]);
    eprintln!("end to end 48×80: max |Δ| = {diff:.2e}");
    assert!(diff < 1e-4, "48×80: max |Δ| = {diff}");

    // The summary `nestdex embed --json` prints, against the fixture's.
    let enc = Dinov3Encoder::new(load("plain")).unwrap();
    let s = enc.features(&[img.view()]).unwrap().summary(0).unwrap();
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("summary_256.json")).unwrap())
            .unwrap();
    let got = serde_json::to_value(&s).unwrap();
    assert_eq!(got["tokens"], want["tokens"]);
    assert_eq!(got.as_object().unwrap().len(), 4);
    for key in ["cls", "registers_mean", "patch_mean"] {
        let (a, b) = (got[key].as_array().unwrap(), want[key].as_array().unwrap());
        assert_eq!(a.len(), 24);
        for (x, y) in a.iter().zip(b) {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() < 1e-4, "{key}: {x} vs {y}");
        }
    }
    // Default selection: CLS and the mean patch, exactly those summary values.
    let mut enc = enc;
    let t = enc.encode(&img.view()).unwrap();
    assert_eq!((t.count, t.dim), (2, 24));
    assert_eq!(&t.data[..24], &s.cls[..]);
    for (a, b) in t.data[24..].iter().zip(&s.patch_mean) {
        assert!((a - b).abs() < 1e-6);
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
    }
}

fn tensors_of(dir: &str) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(fixture(dir).join("model.safetensors"), &Device::Cpu).unwrap()
}

fn write_checkpoint(dir: &Path, tensors: &HashMap<String, Tensor>) {
    copy_dir(&fixture("plain"), dir);
    candle_core::safetensors::save(tensors, dir.join("model.safetensors")).unwrap();
}

#[test]
fn missing_and_mis_shaped_tensors_are_named_with_the_expected_shape() {
    let dir = tmp("broken");
    let mut t = tensors_of("plain");
    t.remove("layer.1.mlp.up_proj.weight");
    write_checkpoint(&dir, &t);
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("model.safetensors")
            && e.contains("missing tensor 'layer.1.mlp.up_proj.weight'")
            && e.contains("[48, 24]"),
        "{e}"
    );

    let mut t = tensors_of("plain");
    t.insert(
        "embeddings.register_tokens".into(),
        Tensor::zeros((1, 3, 24), DType::F32, &Device::Cpu).unwrap(),
    );
    write_checkpoint(&dir, &t);
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("tensor 'embeddings.register_tokens'")
            && e.contains("expected shape [1, 4, 24], got [1, 3, 24]"),
        "{e}"
    );

    // A config that promises a key bias the weights lack.
    let mut t = tensors_of("plain");
    write_checkpoint(&dir, &t);
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    std::fs::write(
        dir.join("config.json"),
        cfg.replace("\"key_bias\": false", "\"key_bias\": true"),
    )
    .unwrap();
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("missing tensor 'layer.0.attention.k_proj.bias' (expected shape [24])"),
        "{e}"
    );

    // An extra tensor is reported as unused, not silently dropped.
    t.insert(
        "layer.2.norm1.weight".into(),
        Tensor::zeros(24, DType::F32, &Device::Cpu).unwrap(),
    );
    write_checkpoint(&dir, &t);
    let m = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32).unwrap();
    assert_eq!(m.unused_tensors(), ["layer.2.norm1.weight"]);

    // Config fields that do not match the weights name the field, before anything is built.
    let t = tensors_of("plain");
    write_checkpoint(&dir, &t);
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let with = |from: &str, to: &str| {
        assert!(cfg.contains(from), "{from}");
        std::fs::write(dir.join("config.json"), cfg.replace(from, to)).unwrap();
        Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
            .unwrap_err()
            .to_string()
    };
    let e = with(
        "\"num_hidden_layers\": 2",
        "\"num_hidden_layers\": 1000000000",
    );
    assert!(
        e.contains("num_hidden_layers") && e.contains("beyond any DINOv3"),
        "{e}"
    );
    let e = with("\"num_hidden_layers\": 2", "\"num_hidden_layers\": 5");
    assert!(
        e.contains("num_hidden_layers is 5") && e.contains("hold 2 blocks"),
        "{e}"
    );
    let e = with("\"hidden_size\": 24", "\"hidden_size\": 48");
    assert!(
        e.contains("hidden_size is 48") && e.contains("cls_token"),
        "{e}"
    );
    std::fs::write(dir.join("config.json"), &cfg).unwrap();
    // Non-finite weights are refused, naming the tensor.
    let mut t = tensors_of("plain");
    let w = &t["layer.0.norm1.weight"];
    let mut v = w.to_vec1::<f32>().unwrap();
    v[3] = f32::NAN;
    t.insert(
        "layer.0.norm1.weight".into(),
        Tensor::from_vec(v, w.dims(), &Device::Cpu).unwrap(),
    );
    write_checkpoint(&dir, &t);
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("'layer.0.norm1.weight' holds NaN or infinite"),
        "{e}"
    );
    // A shard index naming a file outside the directory is refused.
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    std::fs::write(
        dir.join("model.safetensors.index.json"),
        r#"{"weight_map": {"embeddings.cls_token": "../../elsewhere.safetensors"}}"#,
    )
    .unwrap();
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("'../../elsewhere.safetensors' is not a file name inside"),
        "{e}"
    );
    std::fs::remove_file(dir.join("model.safetensors.index.json")).unwrap();
    write_checkpoint(&dir, &tensors_of("plain"));

    // No weights at all.
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    let e = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no model.safetensors"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn model_prefixed_and_sharded_checkpoints_load_the_same_network() {
    // transformers 5 state dicts put the blocks under `model.layer.N`; big checkpoints come in
    // shards with an index.
    let e = expected();
    let dir = tmp("sharded");
    copy_dir(&fixture("plain"), &dir);
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    let t = tensors_of("plain");
    let (mut a, mut b) = (HashMap::new(), HashMap::new());
    let mut map = serde_json::Map::new();
    for (name, v) in t {
        let name = name.replace("layer.", "model.layer.");
        let shard = if name.starts_with("model.layer.1") {
            b.insert(name.clone(), v);
            "model-00002-of-00002.safetensors"
        } else {
            a.insert(name.clone(), v);
            "model-00001-of-00002.safetensors"
        };
        map.insert(name, shard.into());
    }
    candle_core::safetensors::save(&a, dir.join("model-00001-of-00002.safetensors")).unwrap();
    candle_core::safetensors::save(&b, dir.join("model-00002-of-00002.safetensors")).unwrap();
    std::fs::write(
        dir.join("model.safetensors.index.json"),
        serde_json::json!({"metadata": {}, "weight_map": map}).to_string(),
    )
    .unwrap();
    let m = Dinov3Vit::load(&dir, &Device::Cpu, DType::F32).unwrap();
    assert!(m.unused_tensors().is_empty(), "{:?}", m.unused_tensors());
    let out = m.forward(&e["pixel_values_64"]).unwrap();
    assert!(max_abs_diff(&out.hidden, &e["plain/hidden_64"]) < 1e-4);
    assert_ne!(m.weights_id(), load("plain").weights_id());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn f16_and_bf16_stay_close_to_f32() {
    let e = expected();
    for (dtype, tol) in [(DType::F16, 1e-2), (DType::BF16, 1e-1)] {
        let m = Dinov3Vit::load(fixture("plain"), &Device::Cpu, dtype).unwrap();
        let out = m.forward(&e["pixel_values_64"]).unwrap();
        assert_eq!(out.hidden.dtype(), dtype);
        let diff = max_abs_diff(&out.hidden, &e["plain/hidden_64"]);
        eprintln!("{dtype:?}: max |Δ| = {diff:.2e}");
        assert!(diff < tol, "{dtype:?}: max |Δ| = {diff}");
    }
}

// ---- the embedding cache ----

const H: usize = 24;
const W: usize = 40;

fn frame(seed: usize) -> Vec<u8> {
    (0..H * W * 3)
        .map(|i| ((i * 7 + seed * 131) % 251) as u8)
        .collect()
}

fn episode(len: usize, frame_steps: &[usize], seed: usize) -> Episode {
    let mut ep = Episode::skill_demo(
        (0..len).map(|t| t as f64 * 0.01).collect(),
        Signal::zeros(len, 2),
        Signal::zeros(len, 2),
    );
    let mut cam = CameraFrames::new(H, W);
    for (k, &s) in frame_steps.iter().enumerate() {
        cam.push(s, &frame(seed * 10 + k)).unwrap();
    }
    ep.cameras.insert("wrist".into(), cam);
    ep
}

fn dataset(dir: &Path, seeds: &[usize]) {
    let _ = std::fs::remove_dir_all(dir);
    let mut d = DatasetDescription::skill_demos(
        "cache-test",
        100.0,
        "right",
        vec!["a".into(), "b".into()],
        vec![],
    );
    d.cameras.push(CameraDescription {
        name: "wrist".into(),
        height: H,
        width: W,
        fps: 20.0,
    });
    let mut ds = Dataset::create(dir, d).unwrap();
    for &s in seeds {
        ds.append(&episode(10, &[0, 4, 8], s)).unwrap();
    }
}

/// Counts the frames it embeds.
struct Counting {
    inner: Dinov3Encoder,
    frames: usize,
}

impl ImageEncoder for Counting {
    fn token_count(&self) -> usize {
        self.inner.token_count()
    }
    fn token_dim(&self) -> usize {
        self.inner.token_dim()
    }
    fn encode(&mut self, image: &ImageView<'_>) -> nestdex_core::Result<Tokens> {
        self.frames += 1;
        self.inner.encode(image)
    }
}

impl CacheableEncoder for Counting {
    fn identity(&self) -> String {
        self.inner.identity()
    }
    fn encode_batch(&mut self, images: &[ImageView<'_>]) -> nestdex_core::Result<Vec<Tokens>> {
        self.frames += images.len();
        self.inner.encode_batch(images)
    }
}

/// Batched and single-image forwards round differently (other matrix-product blocking).
fn assert_close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
}

fn tiny_encoder(seed: u64) -> Counting {
    let cfg = Dinov3Config {
        hidden_size: 16,
        intermediate_size: 32,
        num_hidden_layers: 1,
        num_attention_heads: 2,
        num_register_tokens: 4,
        ..Dinov3Config::default()
    };
    let m = Dinov3Vit::random(cfg, seed, &Device::Cpu, DType::F32).unwrap();
    Counting {
        inner: Dinov3Encoder::new(m)
            .unwrap()
            .with_preprocess(Preprocess::new(32, 32))
            .unwrap(),
        frames: 0,
    }
}

#[test]
fn cache_is_built_reused_updated_and_never_silently_stale() {
    let dir = tmp("cache-ds");
    dataset(&dir, &[1, 2]);
    let mut enc = tiny_encoder(9);
    let id = enc.identity();

    // Built: every frame embedded once, stored beside the dataset under the identity.
    let (cache, report) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert!(
        matches!(&report.status, CacheStatus::Built { reason } if reason == "no cache file"),
        "{report:?}"
    );
    assert_eq!((report.embedded_frames, enc.frames), (6, 6));
    assert_eq!(report.path, cache_path(&dir, "wrist", &id));
    assert!(report.path.starts_with(dir.join("embeddings")));
    assert!(report.path.exists());
    assert_eq!((cache.episodes(), cache.frames(1)), (2, 3));
    assert_eq!((cache.token_count(), cache.token_dim()), (2, 16));
    // The tokens are the encoder's own, frame by frame.
    let direct = enc
        .inner
        .encode(&ImageView::new(W, H, &frame(21)).unwrap())
        .unwrap();
    assert_close(cache.tokens(1, 1).unwrap(), &direct.data);
    // The dataset still opens and ignores the cache directory.
    assert_eq!(Dataset::open(&dir).unwrap().len(), 2);

    // Reused: nothing embedded, identical tokens; the strict reader agrees.
    let (again, report) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert_eq!(report.status, CacheStatus::Fresh);
    assert_eq!((report.reused_episodes, enc.frames), (2, 6));
    assert_eq!(again, cache);
    let strict = EmbeddingCache::open(&dir, "wrist", &id).unwrap();
    assert_eq!(strict, cache);
    // Frame lookup by control step: frames at steps 0, 4, 8.
    assert_eq!(strict.tokens_at_step(0, 5), strict.tokens(0, 1));
    assert_eq!(strict.tokens_at_step(0, 9), strict.tokens(0, 2));
    let mut buf = vec![0f32; strict.frame_len()];
    strict.fill_at_step(1, 4, &mut buf).unwrap();
    assert_eq!(&buf[..], strict.tokens(1, 1).unwrap());

    // An appended episode: the strict reader refuses, build_or_load embeds only it.
    let mut ds = Dataset::open(&dir).unwrap();
    ds.append(&episode(10, &[0, 4, 8], 3)).unwrap();
    let e = EmbeddingCache::open(&dir, "wrist", &id)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("stale embedding cache") && e.contains("holds 2 episodes, the dataset has 3"),
        "{e}"
    );
    let (cache3, report) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert_eq!(
        report.status,
        CacheStatus::Updated {
            stale: vec![2],
            dropped: 0
        }
    );
    assert_eq!(
        (report.reused_episodes, report.embedded_frames, enc.frames),
        (2, 3, 9)
    );
    assert_eq!(cache3.tokens(0, 2), cache.tokens(0, 2));

    // Re-recorded frames with the same counts (episode 1 gets other pixels): detected by the
    // fingerprint, and only that episode is embedded again.
    let saved = std::fs::read(cache3.path()).unwrap();
    dataset(&dir, &[1, 5, 3]);
    std::fs::create_dir_all(dir.join("embeddings")).unwrap();
    std::fs::write(cache3.path(), &saved).unwrap();
    let e = EmbeddingCache::open(&dir, "wrist", &id)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("episode 1: camera 'wrist' frames changed"),
        "{e}"
    );
    let before = enc.frames;
    let (fixed, r) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert_eq!(
        r.status,
        CacheStatus::Updated {
            stale: vec![1],
            dropped: 0
        }
    );
    assert_eq!(enc.frames - before, 3);
    let direct = enc
        .inner
        .encode(&ImageView::new(W, H, &frame(51)).unwrap())
        .unwrap();
    assert_close(fixed.tokens(1, 1).unwrap(), &direct.data);
    assert_eq!(fixed.tokens(2, 0), cache3.tokens(2, 0));
    assert_eq!(EmbeddingCache::open(&dir, "wrist", &id).unwrap(), fixed);

    // A shorter dataset: the extra entry is dropped.
    let saved = std::fs::read(fixed.path()).unwrap();
    dataset(&dir, &[1, 5]);
    std::fs::create_dir_all(dir.join("embeddings")).unwrap();
    std::fs::write(fixed.path(), &saved).unwrap();
    let (short, r) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert_eq!(
        r.status,
        CacheStatus::Updated {
            stale: vec![],
            dropped: 1
        }
    );
    assert_eq!(short.episodes(), 2);
    assert_eq!(short.tokens(1, 1), fixed.tokens(1, 1));
    let fixed = short;

    // Another encoder (other weights) neither reads nor clobbers this cache.
    let mut other = tiny_encoder(10);
    let e = EmbeddingCache::open(&dir, "wrist", &other.identity())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no cache file for this encoder"), "{e}");
    let (oc, r) = EmbeddingCache::build_or_load(&dir, "wrist", &mut other).unwrap();
    assert!(matches!(r.status, CacheStatus::Built { .. }));
    assert_ne!(oc.tokens(0, 0), fixed.tokens(0, 0));
    assert_eq!(EmbeddingCache::open(&dir, "wrist", &id).unwrap(), fixed);

    // A cache file under this identity's name but written by someone else is rebuilt.
    std::fs::copy(oc.path(), fixed.path()).unwrap();
    let e = EmbeddingCache::open(&dir, "wrist", &id)
        .unwrap_err()
        .to_string();
    assert!(e.contains("built by encoder"), "{e}");
    let (_, r) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert!(
        matches!(&r.status, CacheStatus::Built { reason } if reason.contains("another encoder")),
        "{r:?}"
    );
    // A truncated file too.
    std::fs::write(fixed.path(), b"garbage").unwrap();
    let (c, r) = EmbeddingCache::build_or_load(&dir, "wrist", &mut enc).unwrap();
    assert!(
        matches!(&r.status, CacheStatus::Built { reason } if reason.contains("unreadable")),
        "{r:?}"
    );
    assert_eq!(c, fixed);

    // Unknown camera.
    let e = EmbeddingCache::build_or_load(&dir, "top", &mut enc)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no camera 'top'") && e.contains("wrist"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_weights_id_is_the_files_sha256() {
    // `sha256sum crates/vision/tests/fixtures/dinov3_tiny/plain/model.safetensors` (coreutils):
    // the digest the Hugging Face Hub shows for the file.
    assert_eq!(
        load("plain").weights_id(),
        "sha256:752f37cdada72c5fd0c4f4c29a842754b7cfdfb2f9a23146b2d88d51d56c6cb6"
    );
    assert_ne!(load("gated").weights_id(), load("plain").weights_id());
}
