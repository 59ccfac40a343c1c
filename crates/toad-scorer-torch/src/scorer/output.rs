//! Turning what the module returns and what tch reports into checked values and
//! [`TorchScorerError`](crate::TorchScorerError)s: the error mapping, the output type and shape
//! checks, and the descriptions quoted in errors.

use tch::jit::IValue;
use tch::{Kind, TchError, Tensor};
use toad_reward::RewardError;

use crate::error::{TorchScorerError as Error, brief};

pub(super) fn reward_error(e: Error) -> RewardError {
    RewardError::scorer_source(format!("TorchScript scorer: {e}"), e)
}

pub(super) fn module_error(method: &'static str, source: TchError) -> Error {
    Error::Module {
        method,
        message: brief(&source),
        source,
    }
}

pub(super) fn output_tensor(method: &'static str, value: IValue) -> Result<Tensor, Error> {
    match value {
        IValue::Tensor(t) => {
            let kind = t.f_kind().map_err(|e| module_error(method, e))?;
            if kind != Kind::Float {
                return Err(Error::OutputDtype {
                    method,
                    got: format!("{kind:?}"),
                });
            }
            Ok(t)
        }
        other => Err(Error::OutputType {
            method,
            expected: "a float32 Tensor",
            got: describe(&other),
        }),
    }
}

pub(super) fn check_shape(
    method: &'static str,
    t: &Tensor,
    want: &[i64],
    words: &str,
) -> Result<(), Error> {
    let got = t.size();
    if got != want {
        return Err(Error::OutputShape {
            method,
            expected: format!("{words} = {want:?}"),
            got,
        });
    }
    Ok(())
}

/// The largest |a − b| (NaN against NaN and equal infinities count 0).
pub(super) fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&a, &b)| match (a, b) {
            (a, b) if a.is_nan() && b.is_nan() => 0.0,
            // NaN on one side only is a disagreement (f64::max would drop a NaN difference).
            (a, b) if a.is_nan() || b.is_nan() => f64::INFINITY,
            (a, b) if a == b => 0.0,
            (a, b) => (a - b).abs(),
        })
        .fold(0.0, f64::max)
}

pub(super) fn describe(v: &IValue) -> String {
    match v {
        IValue::None => "None".into(),
        IValue::Tensor(t) => format!("a Tensor of shape {:?}", t.size()),
        IValue::Double(x) => format!("the float {x}"),
        IValue::Int(x) => format!("the int {x}"),
        IValue::Bool(x) => format!("the bool {x}"),
        IValue::Tuple(items) => format!("a tuple of {} values", items.len()),
        IValue::String(s) => format!("the string {s:?}"),
        IValue::StringList(l) => format!("a list of {} strings", l.len()),
        IValue::TensorList(l) => format!("a list of {} Tensors", l.len()),
        IValue::GenericList(l) => format!("a list of {} values", l.len()),
        IValue::GenericDict(_) => "a dict".into(),
        _ => "another value".into(),
    }
}
