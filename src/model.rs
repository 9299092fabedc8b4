//! The track-state classifier: the exported ONNX DCNN, run with tract.
//!
//! Loading checks the model against the running feature configuration — input shape
//! `[1, 1, scales, columns]`, ten output probabilities, the classes TSS1..TSS10 and the
//! feature-config hash the model was trained on — so a model trained on other features never
//! classifies silently wrong windows.

mod pool;

use crate::wps::FeatureConfig;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// Number of track service states.
pub const CLASSES: usize = 10;

/// Why a model cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read the model {path}: {cause}")]
    Io {
        /// The model file.
        path: PathBuf,
        /// The cause (in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// tract could not parse or optimise it.
    #[error("cannot load the model {path}: {message}")]
    Load {
        /// The model file.
        path: PathBuf,
        /// tract's account.
        message: String,
    },
    /// Metadata the daemon relies on is missing or wrong.
    #[error("the model {path}: {what}")]
    Metadata {
        /// The model file.
        path: PathBuf,
        /// What is wrong, with the value found.
        what: String,
    },
    /// The model's input or output shape does not fit the configuration.
    #[error("the model {path} has {what} {found}, the configuration needs {expected}")]
    Shape {
        /// The model file.
        path: PathBuf,
        /// Input or output.
        what: &'static str,
        /// The model's shape.
        found: String,
        /// The configuration's.
        expected: String,
    },
    /// The file is not the pinned one.
    #[error("the model {path} has SHA-256 {found}, model.sha256 pins {pinned}")]
    Pin {
        /// The model file.
        path: PathBuf,
        /// Its digest.
        found: String,
        /// The configured digest.
        pinned: String,
    },
    /// The model was trained on features computed otherwise.
    #[error(
        "the model {path} was trained on features with hash {model}, the [features] settings \
         given have hash {running}: leave [features] out (the model's own are used) or \
         retrain the model on these"
    )]
    FeatureHash {
        /// The model file.
        path: PathBuf,
        /// The hash in the model's metadata.
        model: String,
        /// The running configuration's hash.
        running: String,
    },
    /// A window of the wrong size was given.
    #[error("a window has {found} values, the model takes {expected}")]
    WindowSize {
        /// Values given.
        found: usize,
        /// Values expected.
        expected: usize,
    },
    /// Inference failed.
    #[error("inference failed: {0}")]
    Run(String),
}

/// What a loaded model says about itself.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ModelInfo {
    /// Where it was loaded from.
    pub path: PathBuf,
    /// Architecture name (`compact`, `paper`).
    pub arch: String,
    /// Model version.
    pub version: String,
    /// The feature-config hash it was trained on.
    pub feature_hash: String,
    /// First 12 hex digits of the file's SHA-256.
    pub sha256: String,
}

impl ModelInfo {
    /// A short identifier for alarm records: `axlewatch-compact v1 3f2a…`.
    pub fn label(&self) -> String {
        format!("axlewatch-{} v{} {}", self.arch, self.version, self.sha256)
    }
}

/// A loaded, optimised classifier. Cheap to share between threads (`Arc` inside).
#[derive(Clone)]
pub struct Classifier {
    plan: Arc<TypedSimplePlan>,
    info: ModelInfo,
    features: FeatureConfig,
    shape: [usize; 4],
}

fn metadata(model: &InferenceModel, key: &str) -> Option<String> {
    let t = model
        .properties
        .get(&format!("onnx.metadata_props.{key}"))?;
    t.try_as_plain_ram()
        .ok()?
        .to_scalar::<String>()
        .ok()
        .cloned()
}

/// The default `model.path`; when no file is there (the binary installed, or run from
/// another directory), the copy of it built into this binary is used.
pub const BUILT_IN_MODEL_PATH: &str = "models/axlewatch-compact.onnx";

static BUILT_IN_MODEL: &[u8] = include_bytes!("../models/axlewatch-compact.onnx");

/// The bytes of the model at `path`: the file, or the built-in model for
/// [`BUILT_IN_MODEL_PATH`] when no such file exists.
fn model_bytes(path: &Path) -> Result<std::borrow::Cow<'static, [u8]>, ModelError> {
    match std::fs::read(path) {
        Ok(b) => Ok(b.into()),
        Err(e)
            if e.kind() == std::io::ErrorKind::NotFound
                && path == Path::new(BUILT_IN_MODEL_PATH) =>
        {
            tracing::debug!(path = %path.display(), "no such file: the model built into this binary");
            Ok(BUILT_IN_MODEL.into())
        }
        Err(cause) => Err(ModelError::Io {
            path: path.to_path_buf(),
            cause,
        }),
    }
}

impl Classifier {
    /// Loads `path`, checks it against `cfg` when given and, when `pin` is not empty, its
    /// SHA-256 — of the very bytes it loads, read once.
    pub fn load_pinned(
        path: &Path,
        cfg: Option<&FeatureConfig>,
        pin: &str,
    ) -> Result<Classifier, ModelError> {
        let bytes = model_bytes(path)?;
        if !pin.is_empty() {
            let found: String = Sha256::digest(&bytes[..])
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            if !found.eq_ignore_ascii_case(pin) {
                return Err(ModelError::Pin {
                    path: path.to_path_buf(),
                    found,
                    pinned: pin.to_string(),
                });
            }
        }
        let c = Classifier::from_bytes(path, &bytes)?;
        match cfg {
            Some(cfg) => c.trained_on(cfg),
            None => Ok(c),
        }
    }

    /// Loads `path` and checks that it was trained on `cfg`.
    pub fn load(path: &Path, cfg: &FeatureConfig) -> Result<Classifier, ModelError> {
        Classifier::open(path)?.trained_on(cfg)
    }

    /// This model, if it was trained on `cfg`.
    fn trained_on(self, cfg: &FeatureConfig) -> Result<Classifier, ModelError> {
        if self.features.hash() != cfg.hash() {
            return Err(ModelError::FeatureHash {
                path: self.info.path,
                model: self.info.feature_hash,
                running: cfg.hash(),
            });
        }
        Ok(self)
    }

    /// Loads `path` with the feature settings its metadata names (`features`, checked
    /// against its `feature_hash`): the model is the contract for the features it takes.
    pub fn open(path: &Path) -> Result<Classifier, ModelError> {
        Classifier::from_bytes(path, &model_bytes(path)?)
    }

    /// [`Classifier::open`] of the model `bytes` read from `path`.
    fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Classifier, ModelError> {
        let _span = tracing::info_span!("model_load", path = %path.display()).entered();
        let p = path.to_path_buf();
        let load_err = |e: TractError| ModelError::Load {
            path: p.clone(),
            message: format!("{e:#}"),
        };
        let model = tract_onnx::onnx()
            .model_for_read(&mut &*bytes)
            .map_err(load_err)?;
        let meta = |key: &str| {
            metadata(&model, key).ok_or_else(|| ModelError::Metadata {
                path: p.clone(),
                what: format!(
                    "no `{key}` in its metadata (export it with models/training/train.py)"
                ),
            })
        };
        let feature_hash = meta("feature_hash")?;
        let features_json = meta("features")?;
        let cfg: FeatureConfig =
            serde_json::from_str(&features_json).map_err(|e| ModelError::Metadata {
                path: p.clone(),
                what: format!("its `features` {features_json} are not feature settings: {e}"),
            })?;
        if let Err(e) = cfg.validate() {
            return Err(ModelError::Metadata {
                path: p.clone(),
                what: format!("its `features`: {e}"),
            });
        }
        if cfg.hash() != feature_hash {
            return Err(ModelError::Metadata {
                path: p.clone(),
                what: format!(
                    "its `features` have hash {}, its `feature_hash` says {feature_hash}",
                    cfg.hash()
                ),
            });
        }
        let (arch, version) = (meta("arch")?, meta("version")?);
        let classes = meta("classes")?;
        let want: Vec<String> = (1..=CLASSES).map(|i| format!("TSS{i}")).collect();
        if serde_json::from_str::<Vec<String>>(&classes).ok().as_ref() != Some(&want) {
            return Err(ModelError::Metadata {
                path: p.clone(),
                what: format!("classes {classes}, expected {want:?}"),
            });
        }
        let shape = [1, 1, cfg.scales, cfg.columns];
        let input = model.input_fact(0).map_err(load_err)?;
        let dims = input.shape.dims().collect::<Vec<_>>();
        let concrete: Vec<Option<i64>> = dims
            .iter()
            .map(|d| d.concretize().and_then(|d| d.to_i64().ok()))
            .collect();
        let fits = concrete.len() == 4
            && concrete
                .iter()
                .zip(shape)
                .all(|(d, want)| d.is_none_or(|d| d == want as i64));
        if !fits {
            return Err(ModelError::Shape {
                path: p.clone(),
                what: "input",
                found: format!("{:?}", input.shape),
                expected: format!("{shape:?}"),
            });
        }
        // A fixed input shape before optimising lets tract pick its kernels (symbolic shapes
        // ran ~1.9x slower).
        let mut typed = model
            .with_input_fact(0, f32::fact(shape).into())
            .and_then(|m| m.into_optimized())
            .map_err(load_err)?;
        let pools = pool::speed_up(&mut typed).map_err(load_err)?;
        tracing::debug!(pools, "2x2 max-pools run by axlewatch's own op");
        let out = typed.output_fact(0).map_err(load_err)?;
        let out_shape: Option<Vec<usize>> = out.shape.as_concrete().map(|s| s.to_vec());
        if out_shape.as_deref().map(|s| s.iter().product::<usize>()) != Some(CLASSES) {
            return Err(ModelError::Shape {
                path: p.clone(),
                what: "output",
                found: format!("{:?}", out.shape),
                expected: format!("[1, {CLASSES}]"),
            });
        }
        let plan = typed.into_runnable().map_err(load_err)?;
        let digest = Sha256::digest(bytes);
        let sha256: String = digest[..6].iter().map(|b| format!("{b:02x}")).collect();
        Ok(Classifier {
            plan,
            info: ModelInfo {
                path: p.clone(),
                arch,
                version,
                feature_hash,
                sha256,
            },
            features: cfg,
            shape,
        })
    }

    /// What the model says about itself.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The feature settings it was trained on: what the daemon computes for it.
    pub fn features(&self) -> &FeatureConfig {
        &self.features
    }

    /// Class probabilities (TSS1..TSS10) of one window `[scales × columns]`, row-major.
    pub fn classify(&self, features: &[f32]) -> Result<[f32; CLASSES], ModelError> {
        let expected = self.shape.iter().product();
        if features.len() != expected {
            return Err(ModelError::WindowSize {
                found: features.len(),
                expected,
            });
        }
        let run = |e: TractError| ModelError::Run(format!("{e:#}"));
        let input = Tensor::from_shape(&self.shape, features).map_err(run)?;
        let out = self.plan.run(tvec!(input.into())).map_err(run)?;
        let view = out[0].to_plain_array_view::<f32>().map_err(run)?;
        let mut p = [0f32; CLASSES];
        for (o, v) in p.iter_mut().zip(view.iter()) {
            *o = *v;
        }
        Ok(p)
    }
}

/// The most probable class (0-based) and its probability.
pub fn argmax(p: &[f32; CLASSES]) -> (usize, f32) {
    p.iter().copied().enumerate().fold(
        (0, f32::MIN),
        |best, (i, v)| if v > best.1 { (i, v) } else { best },
    )
}

/// Precision, recall and F1 of one class.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClassScore {
    /// 1..=10.
    pub tss: u8,
    /// Of the windows called this class, the share that were.
    pub precision: f64,
    /// Of the windows of this class, the share called so.
    pub recall: f64,
    /// Harmonic mean of the two.
    pub f1: f64,
    /// Windows of this class.
    pub support: u64,
}

/// Classification figures of a labelled set.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// Share of windows classified right.
    pub accuracy: f64,
    /// Per class, TSS1..TSS10.
    pub per_class: Vec<ClassScore>,
    /// `confusion[truth][predicted]`, 0-based classes.
    pub confusion: Vec<Vec<u64>>,
    /// Windows evaluated.
    pub windows: u64,
}

impl Evaluation {
    /// Figures from (truth, predicted) pairs of 0-based classes.
    pub fn from_pairs(pairs: impl IntoIterator<Item = (usize, usize)>) -> Evaluation {
        let mut cm = vec![vec![0u64; CLASSES]; CLASSES];
        for (t, p) in pairs {
            cm[t][p] += 1;
        }
        let n: u64 = cm.iter().flatten().sum();
        let right: u64 = (0..CLASSES).map(|k| cm[k][k]).sum();
        let per_class = (0..CLASSES)
            .map(|k| {
                let tp = cm[k][k] as f64;
                let called: u64 = cm.iter().map(|row| row[k]).sum();
                let support: u64 = cm[k].iter().sum();
                let precision = tp / (called.max(1) as f64);
                let recall = tp / (support.max(1) as f64);
                let f1 = if precision + recall > 0.0 {
                    2.0 * precision * recall / (precision + recall)
                } else {
                    0.0
                };
                ClassScore {
                    tss: k as u8 + 1,
                    precision,
                    recall,
                    f1,
                    support,
                }
            })
            .collect();
        Evaluation {
            accuracy: right as f64 / n.max(1) as f64,
            per_class,
            confusion: cm,
            windows: n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluation_counts_as_defined() {
        // 3 windows of TSS1 (one called TSS2), 1 of TSS2 called right.
        let e = Evaluation::from_pairs([(0, 0), (0, 0), (0, 1), (1, 1)]);
        assert_eq!(e.windows, 4);
        assert!((e.accuracy - 0.75).abs() < 1e-12);
        assert_eq!(e.confusion[0][1], 1);
        let c1 = &e.per_class[0];
        assert!((c1.precision - 1.0).abs() < 1e-12 && (c1.recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((c1.f1 - 0.8).abs() < 1e-12);
        let c2 = &e.per_class[1];
        assert!((c2.precision - 0.5).abs() < 1e-12 && (c2.recall - 1.0).abs() < 1e-12);
        assert_eq!(e.per_class[5].support, 0);
        assert_eq!(e.per_class[5].f1, 0.0);
    }

    #[test]
    fn argmax_picks_the_largest() {
        let mut p = [0.05f32; CLASSES];
        p[6] = 0.5;
        assert_eq!(argmax(&p), (6, 0.5));
    }
}
