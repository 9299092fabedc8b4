"""Writes the feature settings a model was trained on into its ONNX metadata (`features`,
JSON), from the dataset it was trained on, so that the model carries its own contract: the
daemon computes the features the model's metadata names, and the operator's configuration
names only the model. train.py writes it on export; this stamps models exported before.

    python models/training/stamp_features.py MODEL.onnx DATASET_DIR
"""
import argparse
import json
import pathlib

import onnx


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=pathlib.Path)
    ap.add_argument("dataset", type=pathlib.Path, help="a directory with dataset.json")
    a = ap.parse_args()
    meta = json.loads((a.dataset / "dataset.json").read_text())
    m = onnx.load(a.model)
    props = {p.key: p.value for p in m.metadata_props}
    if props.get("feature_hash") != meta["feature_hash"]:
        raise SystemExit(
            f"{a.model} was trained on features {props.get('feature_hash')}, "
            f"{a.dataset} has {meta['feature_hash']}: not its dataset"
        )
    for p in list(m.metadata_props):
        if p.key == "features":
            m.metadata_props.remove(p)
    p = m.metadata_props.add()
    p.key, p.value = "features", json.dumps(meta["feature_config"], sort_keys=True)
    onnx.save(m, a.model)
    print(f"{a.model}: features {p.value}")


if __name__ == "__main__":
    main()
