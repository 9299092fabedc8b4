//! A faster 2×2, stride-2 max-pool for tract.
//!
//! tract 0.23 runs such a pool (every pool of both shipped models) through its generic loop,
//! with bounds checks on each of the four taps: profiled on the load run, that loop was 12%
//! of the daemon's time, about a fifth of the model's. This op computes the same maxima in
//! the same order (so the same bits, signed zeros included) a row pair at a time without
//! bounds checks. [`speed_up`] swaps it in for every pool it stands for after optimisation.

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::*;
use tract_onnx::tract_core::ops::cnn::{OptMaxPool, PaddingSpec};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Max-pool with a 2×2 kernel and stride 2, no padding, over an NCHW f32 tensor (an odd last
/// row or column is dropped, as the pool it replaces does).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct MaxPool2x2;

impl Op for MaxPool2x2 {
    fn name(&self) -> StaticName {
        "MaxPool2x2".into()
    }

    fn as_typed(&self) -> Option<&dyn TypedOp> {
        Some(self)
    }
}

impl EvalOp for MaxPool2x2 {
    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let [input] = &*inputs else {
            bail!("MaxPool2x2 takes one input, got {}", inputs.len());
        };
        let &[n, c, h, w] = input.shape() else {
            bail!("MaxPool2x2 wants NCHW, got shape {:?}", input.shape());
        };
        let (oh, ow) = (h / 2, w / 2);
        let plain = input.try_as_plain_ram()?;
        let x = plain.as_slice::<f32>()?;
        // Written in place: a Vec handed to `Tensor::from_shape` would be copied once more.
        let mut tensor = Tensor::zero::<f32>(&[n, c, oh, ow])?;
        let mut view = tensor.try_as_plain_ram_mut()?;
        let out = view.as_slice_mut::<f32>()?;
        for (plane, o) in x.chunks_exact(h * w).zip(out.chunks_exact_mut(oh * ow)) {
            for (oy, o_row) in o.chunks_exact_mut(ow).enumerate() {
                let r0 = plane[2 * oy * w..][..2 * ow].chunks_exact(2);
                let r1 = plane[(2 * oy + 1) * w..][..2 * ow].chunks_exact(2);
                // The order of the pool it replaces (it matters for the sign of a zero).
                for ((m, a), b) in o_row.iter_mut().zip(r0).zip(r1) {
                    *m = f32::MIN.max(a[0]).max(a[1]).max(b[0]).max(b[1]);
                }
            }
        }
        Ok(tvec!(tensor.into_tvalue()))
    }

    fn eval_out_of_plan(&self, inputs: TVec<TValue>) -> TractResult<Option<TVec<TValue>>> {
        Ok(Some(EvalOp::eval(
            self,
            &EvalContext::out_of_plan(),
            inputs,
        )?))
    }
}

impl TypedOp for MaxPool2x2 {
    fn as_op(&self) -> &dyn Op {
        self
    }

    fn as_op_mut(&mut self) -> &mut dyn Op {
        self
    }

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let s = inputs[0]
            .shape
            .as_concrete()
            .context("MaxPool2x2 needs a fixed shape")?;
        let &[n, c, h, w] = s else {
            bail!("MaxPool2x2 wants NCHW, got shape {s:?}");
        };
        Ok(tvec!(f32::fact([n, c, h / 2, w / 2])))
    }
}

/// Whether `pool` (in `model`) is a pool [`MaxPool2x2`] computes exactly.
fn replaceable(model: &TypedModel, node: &TypedNode, pool: &OptMaxPool) -> bool {
    let spec = &pool.pool_spec;
    let ones = |v: &Option<TVec<usize>>| v.as_ref().is_none_or(|v| v.iter().all(|&d| d == 1));
    let input = model.outlet_fact(node.inputs[0]);
    pool.with_index_outputs.is_none()
        && spec.data_format == DataFormat::NCHW
        && *spec.kernel_shape == [2, 2]
        && spec.strides.as_deref() == Some(&[2, 2][..])
        && ones(&spec.dilations)
        && match &spec.padding {
            PaddingSpec::Valid => true,
            PaddingSpec::Explicit(a, b) | PaddingSpec::ExplicitOnnxPool(a, b, false) => {
                a.iter().chain(b).all(|&p| p == 0)
            }
            _ => false,
        }
        && input.is_ok_and(|f| {
            f.datum_type == f32::datum_type() && f.shape.as_concrete().is_some_and(|s| s.len() == 4)
        })
}

/// Replaces every pool of an optimised model that [`MaxPool2x2`] computes exactly; returns
/// how many.
pub fn speed_up(model: &mut TypedModel) -> TractResult<usize> {
    let pools: Vec<usize> = model
        .nodes()
        .iter()
        .filter(|n| {
            n.op_as::<OptMaxPool>()
                .is_some_and(|p| replaceable(model, n, p))
        })
        .map(|n| n.id)
        .collect();
    for &id in &pools {
        let node = model.node(id);
        let patch = TypedModelPatch::replace_single_op(model, node, &node.inputs, MaxPool2x2)?;
        patch.apply(model)?;
    }
    Ok(pools.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tract release this op was written and checked against (its `internal` API and
    /// the optimised pool it replaces change between releases without notice).
    const WRITTEN_AGAINST_TRACT: &str = "0.23.10";

    #[test]
    fn tract_is_the_version_pool_rs_was_written_against() {
        let lock = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock"));
        let mut packages = lock.split("[[package]]");
        let tract_core = packages
            .find(|p| p.contains("\nname = \"tract-core\"\n"))
            .expect("tract-core in Cargo.lock");
        let version = tract_core
            .lines()
            .find_map(|l| l.strip_prefix("version = "))
            .expect("a version line")
            .trim_matches('"');
        assert_eq!(
            version, WRITTEN_AGAINST_TRACT,
            "tract changed: src/model/pool.rs uses tract's internal API and replaces its \
             optimised max-pool; check that it still compiles to the same bits (the tests \
             below) and still swaps in (`speed_up` on both models), then update \
             WRITTEN_AGAINST_TRACT and the exact pin in Cargo.toml"
        );
    }

    /// tract's own pool and ours on the same input: the same bits.
    #[test]
    fn computes_what_the_pool_it_replaces_computes() {
        for (h, w) in [(8, 12), (7, 9), (2, 2), (64, 128)] {
            let mut model = TypedModel::default();
            let shape = [2usize, 3, h, w];
            let x = model.add_source("x", f32::fact(shape)).unwrap();
            let spec = tract_onnx::tract_core::ops::cnn::PoolSpec {
                data_format: DataFormat::NCHW,
                kernel_shape: tvec![2, 2],
                padding: PaddingSpec::Valid,
                dilations: None,
                strides: Some(tvec![2, 2]),
                input_channels: 3,
                output_channels: 3,
            };
            let y = model
                .wire_node(
                    "pool",
                    tract_onnx::tract_core::ops::cnn::MaxPool::new(spec, None),
                    &[x],
                )
                .unwrap();
            model.select_output_outlets(&y).unwrap();
            let tract_own = model.clone().into_optimized().unwrap();
            let mut ours = tract_own.clone();
            assert_eq!(
                speed_up(&mut ours).unwrap(),
                1,
                "{h}x{w}: pool not replaced"
            );
            // Negative, positive, repeated and signed-zero values.
            let data: Vec<f32> = (0..shape.iter().product::<usize>())
                .map(|i| match i % 7 {
                    0 => -0.0,
                    1 => 0.0,
                    k => ((i * 7919) % 1000) as f32 * 0.01 - 3.0 * k as f32,
                })
                .collect();
            let input = Tensor::from_shape(&shape, &data).unwrap();
            let run = |m: TypedModel| {
                let out = m
                    .into_runnable()
                    .unwrap()
                    .run(tvec!(input.clone().into()))
                    .unwrap();
                let v = out[0].to_plain_array_view::<f32>().unwrap();
                (
                    v.shape().to_vec(),
                    v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                )
            };
            assert_eq!(run(ours), run(tract_own), "{h}x{w}");
        }
    }
}
