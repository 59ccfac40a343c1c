use std::path::PathBuf;

use tch::TchError;
use thiserror::Error;

/// Everything that can go wrong loading or running a TorchScript scorer.
///
/// Each message says what was expected, so a user can fix the module or the call; see
/// `docs/scorer-contract.md` for the contract itself.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TorchScorerError {
    /// The module file does not exist.
    #[error(
        "no scorer module at {}: the file does not exist (export one with torch.jit.save, see docs/scorer-contract.md)",
        path.display()
    )]
    NotFound {
        /// The path asked for.
        path: PathBuf,
    },
    /// The module file exists but could not be read.
    #[error("could not read the scorer module {}: {source}", path.display())]
    Io {
        /// The path asked for.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file's SHA-256 is not the one the caller expected.
    #[error(
        "{} has sha256 {actual}, expected {expected}: the file changed or is not the module you meant",
        path.display()
    )]
    Checksum {
        /// The module file.
        path: PathBuf,
        /// The digest asked for (lower-case hex).
        expected: String,
        /// The file's digest (lower-case hex).
        actual: String,
    },
    /// libtorch refused the file: truncated, corrupted, or not a TorchScript archive.
    #[error(
        "{} is not a loadable TorchScript module (truncated, corrupted, or not written by torch.jit.save): {message}",
        path.display()
    )]
    Corrupt {
        /// The module file.
        path: PathBuf,
        /// libtorch's reason, without its C++ backtrace.
        message: String,
        /// The underlying error.
        #[source]
        source: TchError,
    },
    /// The module lacks a method the contract requires.
    #[error(
        "the module has no `{method}` method; the scorer contract needs `{signature}` \
         (mark methods other than forward with @torch.jit.export)"
    )]
    MissingMethod {
        /// The missing method.
        method: &'static str,
        /// What the contract expects of it.
        signature: &'static str,
    },
    /// A method returned a value of the wrong type (not a tensor, not a list of strings, …).
    #[error("`{method}` returned {got}; the scorer contract needs {expected}")]
    OutputType {
        /// The method.
        method: &'static str,
        /// What the contract expects.
        expected: &'static str,
        /// What came back.
        got: String,
    },
    /// A method returned a tensor of the wrong shape.
    #[error("`{method}` returned a tensor of shape {got:?}; the scorer contract needs {expected}")]
    OutputShape {
        /// The method.
        method: &'static str,
        /// The shape expected, in words (`[M]`, `[B, M]`, …) and numbers.
        expected: String,
        /// The shape that came back.
        got: Vec<i64>,
    },
    /// A method returned a tensor of the wrong element type.
    #[error(
        "`{method}` returned {got} values; the scorer contract needs float32 (end the method with .float())"
    )]
    OutputDtype {
        /// The method.
        method: &'static str,
        /// The element type that came back.
        got: String,
    },
    /// A method of the module raised an error (its TorchScript traceback is in the message).
    #[error("`{method}` failed: {message}")]
    Module {
        /// The method.
        method: &'static str,
        /// libtorch's message, without its C++ backtrace.
        message: String,
        /// The underlying error.
        #[source]
        source: TchError,
    },
    /// `encode` produced NaN or infinite features.
    #[error(
        "{count} of {total} feature values `encode` returned are not finite (NaN or ±inf): check the observation"
    )]
    NonFiniteFeatures {
        /// Number of non-finite values.
        count: usize,
        /// Number of feature values.
        total: usize,
    },
    /// The trajectories do not have the number of poses the module scores.
    #[error(
        "the trajectories have {got} poses each, but this module scores trajectories of {expected} poses (its num_poses())"
    )]
    Steps {
        /// The module's `num_poses()`.
        expected: usize,
        /// Poses per trajectory in the batch.
        got: usize,
    },
    /// The score buffer does not have one slot per trajectory (or sub-score).
    #[error("the output buffer has {got} slots, but {expected} are needed")]
    BufferLength {
        /// Slots needed.
        expected: usize,
        /// Slots given.
        got: usize,
    },
    /// Several frames' features cannot be stacked into one batch.
    #[error("the frames' features cannot be stacked for forward_frames: {0}")]
    FrameFeatures(String),
    /// `forward_frames` does not agree with per-frame `forward` on the load-time dry run.
    #[error(
        "forward_frames disagrees with forward on the dry run (largest difference {max_diff:e}): \
         it must equal forward applied frame by frame"
    )]
    FramesDisagree {
        /// The largest absolute difference seen.
        max_diff: f64,
    },
    /// `sub_score_names` and `sub_scores` disagree on the number of columns.
    #[error("sub_score_names() gives {names} names, but sub_scores returns {columns} columns")]
    SubScoreNames {
        /// Number of names.
        names: usize,
        /// Number of columns.
        columns: usize,
    },
    /// Sub-scores were asked of a module without a `sub_scores` method.
    #[error("this module has no `sub_scores` method")]
    NoSubScores,
    /// The module's observation layout is not the one the caller feeds (or it declares none).
    #[error("{}", layout_message(.expected, .found.as_deref()))]
    ObservationLayout {
        /// The layout asked for with `LoadOptions::expect_observation_layout`.
        expected: String,
        /// What the module's `observation_layout()` returned; `None` when it has no such method.
        found: Option<String>,
    },
    /// A member method returned scores of another number of members than `num_members()`.
    #[error(
        "`{method}` returned the scores of {got} members, but num_members() says {declared}: \
         they must agree (N in Tensor[N, M])"
    )]
    MemberCount {
        /// The method.
        method: &'static str,
        /// The module's `num_members()`.
        declared: usize,
        /// The members in the output.
        got: usize,
    },
    /// `member_scores_frames` does not agree with per-frame `member_scores` on the load-time
    /// dry run.
    #[error(
        "member_scores_frames disagrees with member_scores on the dry run (largest difference \
         {max_diff:e}): it must equal member_scores applied frame by frame"
    )]
    MemberFramesDisagree {
        /// The largest absolute difference seen.
        max_diff: f64,
    },
    /// Member scores were asked of a module that is not an ensemble.
    #[error(
        "this module has no members: an ensemble module exports num_members() -> int and \
         member_scores(features, trajectories) -> Tensor[N, M] (see docs/scorer-contract.md)"
    )]
    NoMembers,
    /// glibc's malloc thresholds could not be set (`MallocSettings::apply`).
    #[error("malloc settings: {0}")]
    Malloc(String),
    /// An invalid setting (a thread count of zero, a malformed digest, …).
    #[error("invalid setting: {0}")]
    Setting(String),
}

/// The message of [`TorchScorerError::ObservationLayout`]: what is wrong, and what to do.
fn layout_message(expected: &str, found: Option<&str>) -> String {
    match found {
        None => format!(
            "the module declares no observation layout, but this caller's observations are \
             `{expected}`: a scorer run on tokens of another layout scores garbage, so it is \
             refused; re-export it with `@torch.jit.export def observation_layout(self) -> str: \
             return \"{expected}\"` if it was trained on `{expected}` observations, or retrain \
             it on them (docs/scorer-contract.md)"
        ),
        Some(found) => format!(
            "the module was exported for observations of layout `{found}`, but this caller's \
             observations are `{expected}`: it would score the wrong tokens; retrain and \
             re-export the scorer for `{expected}` (docs/scorer-contract.md)"
        ),
    }
}

/// libtorch's message without the C++ backtrace it appends ("Exception raised from …").
pub(crate) fn brief(err: &TchError) -> String {
    let text = match err {
        TchError::Torch(msg) => msg.clone(),
        other => other.to_string(),
    };
    let cut = text.find("\nException raised from").unwrap_or(text.len());
    let text = text[..cut].trim();
    // Long TorchScript tracebacks end with the Python-side error line, the part worth reading.
    const MAX: usize = 2000;
    if text.len() > MAX {
        let mut start = text.len() - MAX;
        while !text.is_char_boundary(start) {
            start += 1;
        }
        format!("…{}", &text[start..])
    } else {
        text.to_owned()
    }
}

/// True when `err` says that `method` does not exist on the module.
pub(crate) fn is_missing_method(err: &TchError, method: &str) -> bool {
    let text = err.to_string();
    text.contains(&format!("Method '{method}' is not defined"))
}
