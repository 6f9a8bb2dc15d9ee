//! Latency of one receding-horizon `step` with the ONNX models: the fast path (reference
//! predicted slip-free, one batch-1 evaluation) and the full optimisation, on 1 and 2 threads.
//!
//! Needs the ONNX Runtime library of the onnxruntime wheel and exported models:
//! `SLIPMPC_ORT_LIBRARY` (default: found through `python3 -c "import onnxruntime"`) and
//! `SLIPMPC_BENCH_MODELS` (default: `onnx/`, else `target/bench-models`, which `make bench`
//! fills with randomly initialised paper-size models when no trained ones exist).

use std::path::{Path, PathBuf};
use std::process::Command;

use criterion::{Criterion, criterion_group, criterion_main};
use slipmpc::contract::Precision;
use slipmpc::inference::{SplitSlipModel, load_runtime};
use slipmpc::{GaussianBasis, OptimiserConfig, TrajectoryController};
use std::hint::black_box;

fn ort_library() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("SLIPMPC_ORT_LIBRARY") {
        return Some(PathBuf::from(p));
    }
    let out = Command::new("python3")
        .args([
            "-c",
            "import onnxruntime, pathlib; d = pathlib.Path(onnxruntime.__file__).parent / 'capi'; \
             print(max(d.glob('libonnxruntime.so*'), key=lambda p: len(p.name)))",
        ])
        .output()
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    let path = PathBuf::from(text.trim());
    path.is_file().then_some(path)
}

fn models_dir() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("SLIPMPC_BENCH_MODELS") {
        return Some(PathBuf::from(p));
    }
    ["onnx", "target/bench-models"]
        .iter()
        .map(PathBuf::from)
        .find(|d| d.join("actp_encode.onnx").is_file())
}

/// Deterministic context and reference (the values only steer which path runs).
fn inputs() -> (Vec<f32>, Vec<f32>, Vec<f32>, [f32; 6]) {
    let tactile: Vec<f32> = (0..480)
        .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 0.2)
        .collect();
    let robot: Vec<f32> = (0..60)
        .map(|i| if i % 6 == 0 { 0.2 } else { 0.0 })
        .collect();
    let reference: Vec<f32> = (0..10)
        .flat_map(|_| [0.3, 0.05, 0.0, 0.0, 0.0, 0.1])
        .collect();
    (tactile, robot, reference, [0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
}

fn controller(
    dir: &Path,
    suffix: &str,
    rollout: &str,
    precision: Precision,
    threads: usize,
    config: OptimiserConfig,
) -> Option<TrajectoryController<SplitSlipModel>> {
    let env = load_runtime(&ort_library()?).ok()?;
    let model = SplitSlipModel::load(
        env,
        &dir.join(format!("actp_encode{suffix}.onnx")),
        &dir.join(rollout),
        precision,
        10,
        threads,
    )
    .ok()?;
    TrajectoryController::new(model, &GaussianBasis::default(), config).ok()
}

/// The fast path, the default full optimisation, the paper's budget and a two-iteration one.
fn budgets() -> [OptimiserConfig; 4] {
    // Threshold 1.0: nothing is predicted to slip, the reference runs (fast path).
    // Threshold 1e-6: every plan is predicted to slip, so every iteration runs.
    let defaults = OptimiserConfig::default();
    let fast = OptimiserConfig {
        threshold: 1.0,
        ..defaults.clone()
    };
    let full = OptimiserConfig {
        threshold: 1e-6,
        ..defaults.clone()
    };
    // The paper's budget (64 samples, 8 elites) beside the default (40 × 3), and a budget whose
    // optimised steps take ≤ 10 ms on an AVX2 core but which turns the objects more in closed loop
    // (docs/performance.md#closed-loop-budget).
    let full_64 = OptimiserConfig {
        samples: 64,
        elites: 8,
        ..full.clone()
    };
    let full_24x2 = OptimiserConfig {
        samples: 24,
        iterations: 2,
        elites: 4,
        ..full.clone()
    };
    [fast, full, full_64, full_24x2]
}

fn step(c: &mut Criterion) {
    let (Some(dir), Some(_)) = (models_dir(), ort_library()) else {
        eprintln!(
            "controller bench: no models or ONNX Runtime library; run `make bench` (exports \
             models into target/bench-models) or set SLIPMPC_BENCH_MODELS / SLIPMPC_ORT_LIBRARY"
        );
        return;
    };
    eprintln!("controller bench: models from {}", dir.display());
    let (tactile, robot, reference, observed) = inputs();
    let mut group = c.benchmark_group("step");
    group.sample_size(30);
    let [fast, full, full_64, full_24x2] = budgets();
    // Paper-size models (hidden 200) with the fp32 and the int8 rollout graph, the int8 graph of
    // the slip ensemble (the default controller's: plans scored by the bound mean + κ·std), and
    // the small variant (hidden 64), where they are shipped.
    let cases = [
        (
            "paper",
            "",
            "",
            "actp_rollout_slip",
            vec![
                ("fast_path", &fast),
                ("full", &full),
                ("full_64_samples", &full_64),
            ],
        ),
        (
            "paper_int8",
            "",
            "_int8",
            "actp_rollout_slip",
            vec![
                ("fast_path", &fast),
                ("full", &full),
                ("full_64_samples", &full_64),
                ("full_24x2", &full_24x2),
            ],
        ),
        (
            "paper_int8_ensemble",
            "",
            "_int8",
            "actp_rollout_slip_ensemble",
            vec![
                ("fast_path", &fast),
                ("full", &full),
                ("full_24x2", &full_24x2),
            ],
        ),
        (
            "small",
            "_small",
            "",
            "actp_rollout_slip",
            vec![("fast_path", &fast), ("full", &full)],
        ),
    ];
    for (variant, suffix, precision, graph, configs) in cases {
        let rollout = format!("{graph}{suffix}{precision}.onnx");
        if !dir.join(format!("actp_encode{suffix}.onnx")).is_file() || !dir.join(&rollout).is_file()
        {
            continue;
        }
        for threads in [1, 2] {
            for &(label, config) in &configs {
                let kind = if precision.is_empty() {
                    Precision::Fp32
                } else {
                    Precision::Int8
                };
                let model = controller(&dir, suffix, &rollout, kind, threads, config.clone());
                let Some(mut ctl) = model else {
                    eprintln!(
                        "controller bench: could not load the {variant} models in {}",
                        dir.display()
                    );
                    return;
                };
                group.bench_function(format!("{variant}/{label}/{threads}_thread"), |b| {
                    b.iter(|| {
                        let r = ctl.step(&tactile, &robot, &reference, &observed);
                        black_box(r.map(|r| r.command).ok());
                    });
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
