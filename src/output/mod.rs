//! Writers for results. Every writer returns `Result` and writes atomically: to a temporary file
//! in the destination folder, then renamed, so an interrupted run never leaves a half-written
//! file under the final name.

pub mod element_csv;
pub mod export;
pub mod interp;
pub mod plot;
pub mod report;
pub mod snapshot;
pub mod views;
pub mod vtk;

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes a file atomically through a closure that fills a buffered writer.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = temp_path(path);
    // The temporary file goes if the write fails or panics; a renamed file is not touched.
    struct Discard<'a>(&'a Path);
    impl Drop for Discard<'_> {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(self.0);
        }
    }
    let discard = Discard(&tmp);
    let result = (|| {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_ok() {
        std::mem::forget(discard);
    }
    result.map_err(|e| Error::io(path, e))
}

/// The temporary name used while `path` is being written: `.NAME.tmp-PID` beside it.
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Formats a number with 17 significant digits (round-trip exact).
#[inline]
pub fn num(v: f64) -> String {
    format!("{v:.16e}")
}
