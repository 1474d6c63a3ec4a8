//! One 100 Hz control step (20 substeps of 0.5 ms) with the fingers closed on the bottle, MuJoCo
//! against the embedded simulator in one run, and one 64 × 64 wrist-camera frame on each.

use criterion::{Criterion, criterion_group, criterion_main};
use nestdex_kinematics::robots;
use nestdex_mujoco::engine::MjWorld;
use nestdex_sim::camera::CameraConfig;
use nestdex_sim::mujoco::{camera_spec, scene_spec};
use nestdex_sim::objects::ObjectKind;
use nestdex_sim::scene::{GraspScene, GraspTechnique, closing_command};
use nestdex_sim::world::WorldConfig;

fn bench(c: &mut Criterion) {
    // The MuJoCo platform's grasp: the thumb held at the post, the bottle nearer the palm.
    let scene =
        GraspScene::with_technique(ObjectKind::Bottle, 7, 0.0, 0.0, GraspTechnique::ThumbPost);
    let mut sim = scene.world(WorldConfig::default(), 7);
    let (arm, hand) = (robots::arm(), robots::hand());
    let mut mj = MjWorld::new(
        &scene_spec(&sim),
        &arm,
        &hand,
        &robots::hand_capsules(&hand),
        20,
    )
    .unwrap();
    // Close the fingers over 0.5 s on both against the thumb's post, so the hand touches the
    // bottle on both.
    let open = sim.pairs()[0].hand.link.clone();
    let full = closing_command(0.5);
    let mut close = open.clone();
    for step in 1..=50 {
        let c = step as f64 / 50.0;
        for j in 4..close.len() {
            close[j] = open[j] + (full[j] - open[j]) * c;
        }
        sim.pair_mut(0).hand.command.copy_from_slice(&close);
        sim.step();
        mj.command_hand(0, &close).unwrap();
        mj.step().unwrap();
    }
    eprintln!(
        "hand–bottle contacts: MuJoCo {}, nestdex-sim {}",
        mj.hand_object_contacts(0, 0).0,
        sim.objects()[0].contacts
    );
    let mut g = c.benchmark_group("control_step_hand_on_bottle");
    g.bench_function("mujoco", |b| {
        b.iter(|| {
            mj.command_hand(0, &close).unwrap();
            mj.step().unwrap();
        })
    });
    g.bench_function("nestdex_sim", |b| {
        b.iter(|| {
            sim.pair_mut(0).hand.command.copy_from_slice(&close);
            sim.step();
        })
    });
    g.finish();
    let config = CameraConfig::default();
    let spec = camera_spec(&config);
    let mut rgb = Vec::new();
    let mut g = c.benchmark_group("camera_frame_64x64");
    g.bench_function("mujoco_multiray", |b| {
        b.iter(|| mj.render(0, &spec, &mut rgb))
    });
    g.bench_function("nestdex_sim", |b| {
        b.iter(|| nestdex_sim::camera::render(&sim, 0, &config, &mut rgb))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
