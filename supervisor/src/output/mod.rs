//! What a run leaves in its output directory: `trace.csv`, `summary.json`, `figures/`.

pub mod figures;
pub mod nan;
pub mod robust;
pub mod spool;
pub mod stream;
pub mod summary;
pub mod trace;

use std::path::{Path, PathBuf};

/// An output file that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file or directory could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("{path}: cannot draw figure: {reason}")]
    Figure {
        /// The PNG path.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The plant or the controller could not be built (a URDF that cannot be read, say).
    #[error(transparent)]
    Setup(#[from] crate::simulate::BuildError),
    /// The scenario's arm has a joint count this build does not handle.
    #[error("{0} joints: tsm-rt is built for 1 to {max}", max = tsm_core::dof::MAX_DOF)]
    Dof(usize),
    /// The summary could not be serialised.
    #[error("{path}: {source}")]
    Json {
        /// The path.
        path: PathBuf,
        /// The serialiser's error.
        source: serde_json::Error,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io { path: path.to_path_buf(), source }
}

/// Creates `dir` (and parents).
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))
}

/// Writes `trace.csv`, `summary.json` and (when `figures`) `figures/` for a finished trace.
pub fn write_all<const N: usize>(
    out: &Path,
    trace: &crate::simulate::Trace<N>,
    name: &str,
    mode: &str,
    figures: bool,
) -> Result<summary::Summary, OutputError> {
    let summary = summary::Summary::of(trace, name, mode);
    summary.write(&out.join("summary.json"))?;
    write_trace_and_figures(out, trace, name, figures)?;
    Ok(summary)
}

/// Writes `trace.csv` and (when `figures`) `figures/`.
pub fn write_trace_and_figures<const N: usize>(
    out: &Path,
    trace: &crate::simulate::Trace<N>,
    name: &str,
    figures: bool,
) -> Result<(), OutputError> {
    trace::write(&out.join("trace.csv"), trace)?;
    if figures {
        figures::write_all(&out.join("figures"), trace, name)?;
    }
    Ok(())
}
