//! Writing files so that a crash never leaves half of one: the `real` command writes every
//! output this way, and the P_beta calibration cache ([`crate::BetaReferenceCache`]) too.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::EnvError;

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// crash never leaves a half-written file and never destroys the previous version. Creates
/// the folder if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EnvError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// [`write_atomic`] for contents written by `write` as they are produced (a checkpoint
/// serialised straight into the file, never held in memory whole).
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), EnvError> {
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
    let file = std::fs::File::create(&tmp).map_err(|e| failed("cannot create", &tmp, e))?;
    let mut writer = BufWriter::new(file);
    let written = write(&mut writer).and_then(|()| writer.flush());
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(failed("cannot write", &tmp, e));
    }
    let file = writer
        .into_inner()
        .map_err(|e| failed("cannot write", &tmp, e.into_error()))?;
    file.sync_all()
        .map_err(|e| failed("cannot sync", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| failed("cannot move into place", &tmp, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_keeps_the_previous_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("real-files-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("out.bin");
        write_atomic(&path, b"first").unwrap();
        let err = write_atomic_with(&path, |w| {
            w.write_all(b"half of the second")?;
            Err(std::io::Error::other("serialiser failed"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("serialiser failed"), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        write_atomic_with(&path, |w| w.write_all(b"second")).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["out.bin"], "no temporary file is left");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
