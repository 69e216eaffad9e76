//! The neural localiser's own work per live frame — everything but the three model runs —
//! at 640×480 with the real models' tensor sizes: a ViT-L/14 encoder (D = 1024, 32×24 patches
//! of a 448×336 input, CLS + 4 registers), 100 keyframe keypoints, SAM2's 1024×1024 input and
//! three 256×256 masks. Stages: encoder pre-processing, token grid, correspondence, prompts
//! (the matches' and the fallback regions), SAM2 pre-processing, decoder inputs, the three
//! masks at frame size each with its region under the prompt, and the check of each against
//! the keyframe's object (one prompt: a fallback adds a decoder run, a copy of the embedding,
//! three masks and their checks). Single-threaded code;
//! pin it to one core (`taskset -c 0`). The peer in the same run is the weight-free
//! localiser's whole localisation of the same frame. Median and p90 over many repeats.
//!
//! `taskset -c 0 cargo bench -p perception_sidecar --bench neural_overhead [-- --repeats N]`

use std::time::Instant;

use ndarray::{ArrayD, IxDyn};
use osil_sim::synthetic::{table_live_pose, three_object_table};
use osil_sim::{DepthModel, Renderer};
use perception_sidecar::cloud::{sample_points, valid_pixels, DepthFilter};
use perception_sidecar::localize::geometric::{GeometricLocalizer, LocalizeParams};
use perception_sidecar::localize::signature::TargetSignature;
use perception_sidecar::models::features::{
    candidate_regions, correspond, preprocess, prompt_point, FeatureGrid, FeatureParams, PromptRule,
};
use perception_sidecar::models::image_tensor::{image_tensor, IMAGENET};
use perception_sidecar::models::sam2::{decoder_inputs, masks_by_iou, ImageEmbedding, INPUT_SIDE};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

const DIM: usize = 1024;
const KEYPOINTS: usize = 100;
const STAGES: [&str; 8] = [
    "encoder pre-processing",
    "token grid",
    "correspondence",
    "prompts",
    "SAM2 pre-processing",
    "decoder inputs",
    "masks + regions",
    "mask checks",
];

fn random(shape: &[usize], rng: &mut SmallRng) -> ArrayD<f32> {
    ArrayD::from_shape_simple_fn(IxDyn(shape), || rng.random_range(-1.0..1.0))
}

fn percentile(sorted: &[f64], p: usize) -> f64 {
    sorted[(sorted.len() * p / 100).min(sorted.len() - 1)]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let repeats: usize = args
        .iter()
        .position(|a| a == "--repeats")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(60);
    let camera = osil_shared::camera::CameraIntrinsics::d435_640x480();
    let view = Renderer::new(&camera).render(
        &three_object_table(),
        &table_live_pose(),
        &DepthModel::default(),
        2,
    );
    let (frame, truth) = (&view.frame, view.mask(0));
    let depth = DepthFilter::default();
    let params = FeatureParams {
        skip_tokens: 5,
        ..FeatureParams::default()
    };
    let (w, h) = params.model_size();
    let (columns, rows) = ((w / params.patch) as usize, (h / params.patch) as usize);
    let mut rng = SmallRng::seed_from_u64(3);
    let tokens = random(&[1, 5 + columns * rows, DIM], &mut rng);
    let sources: Vec<Vec<f32>> = (0..KEYPOINTS)
        .map(|_| (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    let embedding = ImageEmbedding::new(
        random(&[1, 256, 64, 64], &mut rng),
        Some([
            random(&[1, 32, 256, 256], &mut rng),
            random(&[1, 64, 128, 128], &mut rng),
        ]),
        frame.dimensions(),
        (INPUT_SIDE, INPUT_SIDE),
    )
    .unwrap();
    // Three low-resolution masks: the true object's mask, as logits.
    let masks = ArrayD::from_shape_fn(IxDyn(&[1, 3, 256, 256]), |i| {
        let (u, v) = ((i[3] * 640 / 256) as u32, (i[2] * 480 / 256) as u32);
        if truth.get(u, v) {
            4.0
        } else {
            -4.0
        }
    });
    let iou = ArrayD::from_shape_vec(IxDyn(&[1, 3]), vec![0.5, 0.9, 0.7]).unwrap();
    let keyframe_cloud = sample_points(
        frame,
        &camera,
        &valid_pixels(frame, &camera, &depth, Some(&truth)),
        500,
        1,
    );
    let signature = TargetSignature::of(&keyframe_cloud.points, &keyframe_cloud.colors);
    let geometric = GeometricLocalizer {
        params: LocalizeParams::default(),
        depth,
    };

    let mut stage_ms: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len()];
    let mut totals = Vec::new();
    let mut peer = Vec::new();
    for _ in 0..repeats {
        let embedding = embedding.clone();
        let mut marks = vec![Instant::now()];
        let mut mark = || marks.push(Instant::now());
        let input = preprocess(&frame.color, &params);
        mark();
        let grid = FeatureGrid::from_tokens(&tokens, columns, rows, 5, frame.dimensions()).unwrap();
        mark();
        let found = correspond(&sources, &grid);
        mark();
        let point =
            prompt_point(&found.matches, &grid, PromptRule::Median).unwrap_or((320.0, 240.0));
        let others = candidate_regions(&grid, &found.patch_scores, 0.5);
        mark();
        let sam2_input = image_tensor(&frame.color, INPUT_SIDE, INPUT_SIDE, &IMAGENET);
        mark();
        let decoder = decoder_inputs(embedding, &[point], true);
        mark();
        let segmentations = masks_by_iou(
            &masks,
            &iou,
            frame.dimensions(),
            (INPUT_SIDE, INPUT_SIDE),
            (250.0, 290.0),
        )
        .unwrap();
        mark();
        let score = segmentations
            .iter()
            .map(|s| {
                let pixels = valid_pixels(frame, &camera, &depth, Some(&s.mask));
                let cloud = sample_points(frame, &camera, &pixels, 500, 1);
                signature.similarity(&TargetSignature::of(&cloud.points, &cloud.colors))
            })
            .fold(0.0, f64::max);
        mark();
        std::hint::black_box((input, sam2_input, decoder, score, others));
        for (k, pair) in marks.windows(2).enumerate() {
            stage_ms[k].push((pair[1] - pair[0]).as_secs_f64() * 1e3);
        }
        totals.push((marks[marks.len() - 1] - marks[0]).as_secs_f64() * 1e3);
        let t = Instant::now();
        let found = geometric.localize(&signature, frame, &camera);
        peer.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(found.ok());
    }
    println!(
        "neural localiser per 640×480 frame, all but the model runs (D = {DIM}, {columns}×{rows} patches, {KEYPOINTS} keypoints), {repeats} repeats, ms"
    );
    for (name, times) in STAGES.iter().zip(&mut stage_ms) {
        times.sort_by(f64::total_cmp);
        println!(
            "  {name:<24} median {:6.2}  p90 {:6.2}",
            percentile(times, 50),
            percentile(times, 90)
        );
    }
    totals.sort_by(f64::total_cmp);
    peer.sort_by(f64::total_cmp);
    let (total, geometric_ms) = (percentile(&totals, 50), percentile(&peer, 50));
    println!(
        "  {:<24} median {total:6.2}  p90 {:6.2}  (budget 10 ms)",
        "total",
        percentile(&totals, 90)
    );
    println!(
        "peer: the weight-free localiser on the same frame, median {geometric_ms:.2}  p90 {:.2}; neural overhead / weight-free = {:.2}",
        percentile(&peer, 90),
        total / geometric_ms
    );
}
