//! The shipped model through tract: figures on a freshly generated held-out set (the CI
//! accuracy gate), parity with onnxruntime, and refusal of models that do not fit.

mod common;
use common::{bin, repo};

use axlewatch::model::{Classifier, ModelError};
use axlewatch::wps::FeatureConfig;
use std::process::Command;

const MODEL: &str = "models/axlewatch-compact.onnx";

fn python() -> String {
    std::env::var("AXLEWATCH_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// The figures `train.py` wrote for a shipped model (`models/metrics-<arch>.json`).
fn metrics(arch: &str) -> serde_json::Value {
    let path = repo().join(format!("models/metrics-{arch}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn fresh_held_out_set_meets_the_model_card_and_tract_matches_onnxruntime() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dir.path().join("heldout");
    // A seed used neither for training (23, 24, 21) nor for the card's test set (2).
    let st = Command::new(bin("axlewatch-sim"))
        .args([
            "dataset", "--n", "300", "--seed", "1009", "--quiet", "--out",
        ])
        .arg(&ds)
        .status()
        .unwrap();
    assert!(st.success());
    let probs = dir.path().join("probs.npy");
    let out = Command::new(bin("axlewatch"))
        .args(["eval", "--format", "json", "--quiet", "--model"])
        .arg(repo().join(MODEL))
        .arg("--probabilities")
        .arg(&probs)
        .arg(&ds)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let acc = doc["accuracy"].as_f64().unwrap();
    assert_eq!(doc["windows"], 300);
    assert_eq!(doc["per_class"].as_array().unwrap().len(), 10);
    assert_eq!(doc["confusion"].as_array().unwrap().len(), 10);
    for k in ["precision", "recall", "f1", "tss"] {
        assert!(doc["per_class"][0][k].is_number(), "{k}");
    }
    // The gate: the accuracy the model card reports, less three standard errors of a
    // 300-window estimate. (The issue's 99% target is not met by the shipped model; see
    // models/MODEL_CARD.md.)
    let claimed = metrics("compact")["accuracy"].as_f64().unwrap();
    let gate = claimed - 3.0 * (claimed * (1.0 - claimed) / 300.0).sqrt();
    assert!(
        acc >= gate,
        "accuracy {acc:.4} on a fresh held-out set is below the card's {claimed:.4} − 3σ = {gate:.4}"
    );
    // Parity: the same windows through onnxruntime (PyPI), one thread.
    let p = Command::new(python())
        .arg(repo().join("tests/onnx_parity.py"))
        .arg(repo().join(MODEL))
        .arg(&ds)
        .arg(&probs)
        .args(["100", "1e-4"])
        .output()
        .expect("run python (scripts/test.sh sets AXLEWATCH_PYTHON)");
    let report = String::from_utf8_lossy(&p.stdout);
    assert!(
        p.status.success(),
        "tract vs onnxruntime: {report} {}",
        String::from_utf8_lossy(&p.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    assert_eq!(r["windows"], 100);
    assert_eq!(r["argmax_agree"], 1.0);
}

#[test]
fn both_shipped_models_load_and_say_what_they_are() {
    let cfg = FeatureConfig::default();
    for arch in ["compact", "paper"] {
        let path = repo().join(format!("models/axlewatch-{arch}.onnx"));
        let m = Classifier::load(&path, &cfg).unwrap();
        let info = m.info();
        assert_eq!(info.arch, arch);
        assert_eq!(info.feature_hash, cfg.hash());
        let p = m.classify(&vec![0.0; cfg.scales * cfg.columns]).unwrap();
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-4, "{arch}: {p:?}");
        let e = m.classify(&[0.0; 10]).unwrap_err().to_string();
        assert!(e.contains("10 values") && e.contains("32768"), "{e}");
        // The model carries its feature settings: opened without any, it names them.
        let own = Classifier::open(&path).unwrap();
        assert_eq!(own.features(), &cfg, "{arch}");
        assert_eq!(own.features().hash(), own.info().feature_hash);
    }
}

/// A model whose metadata lacks its feature settings, or whose settings disagree with its
/// own hash, is refused with what is wrong; the daemon never guesses the features.
#[test]
fn a_model_without_its_feature_settings_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(repo().join(MODEL)).unwrap();
    // The metadata value is stored as plain text in the protobuf: change it in place (same
    // length, so the protobuf stays valid).
    let find = |needle: &[u8]| bytes.windows(needle.len()).position(|w| w == needle);
    let at = find(b"\"scales\": 128").expect("the features in the metadata");
    let mut other = bytes.clone();
    other[at..at + 13].copy_from_slice(b"\"scales\": 127");
    let p = dir.path().join("other.onnx");
    std::fs::write(&p, &other).unwrap();
    let e = Classifier::open(&p).err().unwrap().to_string();
    assert!(e.contains("features") && e.contains("hash"), "{e}");
    // The metadata entry's key: protobuf field 1, length 8, then its value (field 2).
    let key = find(b"\x0a\x08features\x12").expect("the key") + 2;
    let mut unnamed = bytes.clone();
    unnamed[key..key + 8].copy_from_slice(b"featureZ");
    let p = dir.path().join("unnamed.onnx");
    std::fs::write(&p, &unnamed).unwrap();
    let e = Classifier::open(&p).err().unwrap().to_string();
    assert!(e.contains("no `features` in its metadata"), "{e}");
}

/// The card compares the two architectures on the same held-out set: their metrics files
/// must say so. Trained from scratch, they must also have seen the same windows; a compact
/// model fine-tuned from another (v8 from v7) names what it started from instead, and the
/// card says the paper model was trained on that one's windows.
#[test]
fn both_models_figures_come_from_the_same_training_and_test_sets() {
    let (compact, paper) = (metrics("compact"), metrics("paper"));
    for key in ["test", "test_windows", "feature_hash"] {
        assert_eq!(compact[key], paper[key], "{key}");
    }
    match compact["fine_tuned_from"].as_str() {
        Some(from) => assert!(!from.is_empty(), "fine_tuned_from names a version"),
        None => {
            for key in ["train", "train_windows"] {
                assert_eq!(compact[key], paper[key], "{key}");
            }
        }
    }
}

#[test]
fn a_model_for_other_features_is_refused_naming_both_hashes() {
    let cfg = FeatureConfig {
        f_max_hz: 1900.0,
        ..FeatureConfig::default()
    };
    let e = Classifier::load(&repo().join(MODEL), &cfg).err().unwrap();
    assert!(matches!(e, ModelError::FeatureHash { .. }), "{e}");
    let s = e.to_string();
    assert!(
        s.contains(&FeatureConfig::default().hash()) && s.contains(&cfg.hash()),
        "{s}"
    );
    let e = Classifier::load(&repo().join("models/nope.onnx"), &FeatureConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("models/nope.onnx"), "{e}");
    // Not an ONNX file at all.
    let e = Classifier::load(&repo().join("Cargo.toml"), &FeatureConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("Cargo.toml"), "{e}");
}

#[test]
fn eval_refuses_a_dataset_of_other_features() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("dataset.json"),
        r#"{"feature_hash": "0000000000000000"}"#,
    )
    .unwrap();
    let out = Command::new(bin("axlewatch"))
        .args(["eval", "--quiet", "--model"])
        .arg(repo().join(MODEL))
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("0000000000000000") && e.contains(&FeatureConfig::default().hash()),
        "{e}"
    );
}

/// A shard that is not what the model takes is refused naming the file and what it should
/// be: float32 windows of the model's shape, uint8 labels, one per window.
#[test]
fn eval_names_the_shard_it_cannot_use() {
    let cfg = FeatureConfig::default();
    let npy = |shape: &str, descr: &str, body: &[u8]| {
        let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        let mut h = b"\x93NUMPY\x01\x00".to_vec();
        let pad = 64 - (10 + dict.len() + 1) % 64;
        h.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
        h.extend_from_slice(dict.as_bytes());
        h.extend(std::iter::repeat_n(b' ', pad));
        h.push(b'\n');
        h.extend_from_slice(body);
        h
    };
    let window = vec![0u8; 4 * cfg.scales * cfg.columns];
    let cases = [
        (
            "float64 windows",
            npy(
                &format!("(1, {}, {})", cfg.scales, cfg.columns),
                "<f8",
                &[window.clone(), window.clone()].concat(),
            ),
            npy("(1,)", "|u1", &[1]),
            &["features_000.npy", "float32"],
        ),
        (
            "windows of another shape",
            npy(
                &format!("(1, {}, {})", cfg.scales, cfg.columns / 2),
                "<f4",
                &window[..window.len() / 2],
            ),
            npy("(1,)", "|u1", &[1]),
            &["features_000.npy", "shape"],
        ),
        (
            "two labels for one window",
            npy(
                &format!("(1, {}, {})", cfg.scales, cfg.columns),
                "<f4",
                &window,
            ),
            npy("(2,)", "|u1", &[1, 1]),
            &["labels_000.npy", "2 labels for 1 windows"],
        ),
    ];
    for (what, features, labels, needles) in cases {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("dataset.json"),
            format!(r#"{{"feature_hash": "{}"}}"#, cfg.hash()),
        )
        .unwrap();
        std::fs::write(dir.path().join("features_000.npy"), features).unwrap();
        std::fs::write(dir.path().join("labels_000.npy"), labels).unwrap();
        let out = Command::new(bin("axlewatch"))
            .args(["eval", "--quiet", "--model"])
            .arg(repo().join(MODEL))
            .arg(dir.path())
            .output()
            .unwrap();
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: accepted");
        for n in needles {
            assert!(e.contains(n), "{what}: {n:?} not in {e}");
        }
    }
}
