//! Output files. Each is written to a temporary file in its folder and renamed into place, so a
//! reader (or a crash) never sees half a file, and an earlier good file is replaced only whole.

pub mod fieldplot;
pub mod plot;
pub mod vtk;

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A file in the system's temporary folder that is removed when this is dropped (for the shipped
/// options files, which PETSc reads from a path).
#[derive(Debug)]
pub struct TempFile(PathBuf);

impl TempFile {
    /// Writes `bytes` to `softbed-PID-NAME` in the temporary folder.
    pub fn write(name: &str, bytes: &[u8]) -> Result<Self> {
        let p = std::env::temp_dir().join(format!("softbed-{}-{name}", std::process::id()));
        write_atomic(&p, bytes)?;
        Ok(TempFile(p))
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes to `path` atomically what `write` puts into a buffered writer: streamed, for outputs
/// too large to build in memory first.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = (|| {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        write(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())?.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Rows as CSV, for the file `path` names in errors. The header is `header` when given (written
/// even with no rows; it must list the rows' fields in order), else the first row's field names.
pub fn csv_bytes<T: serde::Serialize>(
    rows: impl IntoIterator<Item = T>,
    header: Option<&str>,
    path: &Path,
) -> Result<Vec<u8>> {
    let bad = |e: String| Error::Usage(format!("{}: {e}", path.display()));
    let mut w = csv::WriterBuilder::new()
        .has_headers(header.is_none())
        .from_writer(Vec::new());
    if let Some(h) = header {
        w.write_record(h.split(','))
            .map_err(|e| bad(e.to_string()))?;
    }
    for r in rows {
        w.serialize(r).map_err(|e| bad(e.to_string()))?;
    }
    w.into_inner().map_err(|e| bad(e.to_string()))
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::Usage(format!("cannot serialise {}: {e}", path.display())))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}
