//! Writing files so that a crash never leaves half of one: the `real` command writes every
//! output this way, and the P_beta calibration cache ([`crate::BetaReferenceCache`]) too.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::EnvError;

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// crash never leaves a half-written file and never destroys the previous version. Creates
/// the folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EnvError> {
    let failed = |what: &str, at: &Path, error: std::io::Error| EnvError::WriteFile {
        file: path.display().to_string(),
        message: format!("{what} {}: {error}", at.display()),
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| failed("cannot create folder", dir, e))?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp: PathBuf = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let mut file = std::fs::File::create(&tmp).map_err(|e| failed("cannot create", &tmp, e))?;
    file.write_all(bytes)
        .map_err(|e| failed("cannot write", &tmp, e))?;
    file.sync_all()
        .map_err(|e| failed("cannot sync", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| failed("cannot move into place", &tmp, e))?;
    Ok(())
}
