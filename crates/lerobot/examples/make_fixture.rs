//! Cuts the LeRobot tests' fixture collection out of a copilot collection: the first STEPS
//! control steps of its first two episodes, every signal, event and metadata entry kept, the
//! camera frames reduced to 16 × 16 (every 4th pixel of a 64 × 64 frame).
//!
//! ```sh
//! cargo run -p nestdex-lerobot --example make_fixture -- RUN/datasets/bottle-grasp/copilot \
//!     crates/lerobot/tests/fixtures/collection [STEPS]
//! ```

use nestdex_data::{CameraDescription, CameraFrames, Dataset};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let src = args.next().ok_or("source dataset")?;
    let out = args.next().ok_or("output directory")?;
    let steps: usize = args.next().map_or(Ok(60), |s| s.parse())?;
    let ds = Dataset::open(&src)?;
    let mut desc = ds.description().clone();
    let factor = 4;
    for c in &mut desc.cameras {
        c.height /= factor;
        c.width /= factor;
    }
    let mut fixture = Dataset::create(&out, desc.clone())?;
    for e in 0..2 {
        let ep = ds.episode(e)?;
        let keep: Vec<usize> = (0..steps.min(ep.len())).collect();
        let mut cut = ep.select_steps(&keep)?;
        for CameraDescription {
            name,
            height,
            width,
            ..
        } in &desc.cameras
        {
            let frames = &cut.cameras[name];
            let (h0, w0) = (frames.height(), frames.width());
            let mut images = Vec::new();
            for i in 0..frames.len() {
                let f = frames.frame(i).ok_or("frame")?;
                for y in 0..*height {
                    for x in 0..*width {
                        let p = ((y * factor).min(h0 - 1) * w0 + (x * factor).min(w0 - 1)) * 3;
                        images.extend_from_slice(&f[p..p + 3]);
                    }
                }
            }
            let small = CameraFrames::from_parts(*height, *width, frames.steps().to_vec(), images)?;
            cut.cameras.insert(name.clone(), small);
        }
        fixture.append(&cut)?;
    }
    println!(
        "wrote {} episodes of ≤ {steps} steps to {out}",
        fixture.len()
    );
    Ok(())
}
