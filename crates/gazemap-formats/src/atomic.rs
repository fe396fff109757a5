//! How every output file is written, and which outputs are refused.
//!
//! - A new path, or an existing **regular file**: the content goes to a temporary file in the
//!   same directory, which is flushed, synced and renamed over the path only when the whole
//!   content was written. A reader never sees a half-written file, a failed run leaves the old
//!   file as it was, and an existing file keeps its permissions (a new one gets `0644`).
//! - A **symbolic link** is followed: the file it points to is replaced as above and the link
//!   stays a link. A link that points nowhere is refused.
//! - An existing **special file** (a character device such as `/dev/null`, a FIFO, a socket):
//!   there is nothing to rename over and nothing to destroy, so the content is written into it
//!   directly (a failure may have written part of it there, as with any pipe).
//! - A **directory** is refused.
//! - An output that is the **same file as an input** (same device and inode, whatever the
//!   spelling of the path) is refused before anything is computed ([`check_output`], which
//!   also refuses a directory, a dangling link and a missing parent directory up front).

use std::fs::{self, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::FormatError;

/// What an output path is on disk.
enum Target {
    /// A path to create or a regular file to replace (symbolic links resolved), with the
    /// permissions of the file it replaces.
    Replace {
        path: PathBuf,
        permissions: Option<fs::Permissions>,
    },
    /// An existing special file (device, FIFO, socket), written into in place.
    Special,
}

fn io_error(path: &Path, action: &'static str) -> impl FnOnce(std::io::Error) -> FormatError {
    let path = path.to_path_buf();
    move |source| FormatError::Io {
        path,
        action,
        source,
    }
}

fn refused(path: &Path, reason: &str) -> FormatError {
    FormatError::BadOutput {
        path: path.to_path_buf(),
        reason: reason.to_owned(),
    }
}

/// Classifies `path` as an output target (see the module's rules).
fn target(path: &Path) -> Result<Target, FormatError> {
    let link = match fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Ok(Target::Replace {
                path: path.to_path_buf(),
                permissions: None,
            });
        }
        Err(e) => return Err(io_error(path, "cannot inspect the output")(e)),
        Ok(m) => m,
    };
    let (resolved, meta) = if link.file_type().is_symlink() {
        let resolved = fs::canonicalize(path).map_err(|_| {
            refused(
                path,
                "is a symbolic link that points to nothing; give the real path",
            )
        })?;
        let meta = fs::metadata(&resolved).map_err(io_error(&resolved, "cannot inspect"))?;
        (resolved, meta)
    } else {
        (path.to_path_buf(), link)
    };
    if meta.is_dir() {
        return Err(refused(path, "is a directory; give a file name"));
    }
    if meta.is_file() {
        Ok(Target::Replace {
            path: resolved,
            permissions: Some(meta.permissions()),
        })
    } else {
        Ok(Target::Special)
    }
}

/// Writes `path` by the module's rules: `write` fills a buffered temporary file in the same
/// directory, which is flushed, synced and renamed over `path` only if `write` succeeds (on any
/// error the temporary file is removed and `path` is untouched); a symbolic link is followed;
/// a special file (device, FIFO) is written into directly.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<(), FormatError>
where
    F: FnOnce(&mut dyn Write) -> Result<(), FormatError>,
{
    let (path, permissions) = match target(path)? {
        Target::Special => {
            let file = OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(io_error(path, "cannot open for writing"))?;
            let mut out = BufWriter::new(file);
            write(&mut out)?;
            return out.flush().map_err(io_error(path, "cannot write"));
        }
        Target::Replace { path, permissions } => (path, permissions),
    };
    let path = path.as_path();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{file_name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(io_error(path, "cannot create a temporary file beside"))?;
    let mut out = BufWriter::new(tmp);
    write(&mut out)?;
    out.flush().map_err(io_error(path, "cannot write"))?;
    let tmp = out
        .into_inner()
        .map_err(|e| io_error(path, "cannot write")(e.into_error()))?;
    tmp.as_file()
        .sync_all()
        .map_err(io_error(path, "cannot sync"))?;
    // Temporary files are created private (0600): keep the replaced file's permissions, or
    // make a new output an ordinary file.
    let permissions = match permissions {
        Some(p) => Some(p),
        #[cfg(unix)]
        None => {
            use std::os::unix::fs::PermissionsExt;
            Some(fs::Permissions::from_mode(0o644))
        }
        #[cfg(not(unix))]
        None => None,
    };
    if let Some(p) = permissions {
        tmp.as_file()
            .set_permissions(p)
            .map_err(io_error(path, "cannot set the permissions of"))?;
    }
    tmp.persist(path)
        .map_err(|e| io_error(path, "cannot rename the temporary file onto")(e.error))?;
    Ok(())
}

/// Writes `text` to `path` by [`write_atomic`]'s rules.
pub fn write_text_atomic(path: &Path, text: &str) -> Result<(), FormatError> {
    write_bytes_atomic(path, text.as_bytes())
}

/// Writes `bytes` to `path` by [`write_atomic`]'s rules.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    write_atomic(path, |w| w.write_all(bytes).map_err(write_error(path)))
}

/// Checks, before any work, that `output` can be written by these rules and is none of
/// `inputs`: an output that is the same file as an input (same device and inode, so another
/// spelling, a hard link or a symbolic link is caught too) would destroy it; a directory, a
/// dangling symbolic link or a missing parent directory would fail only after the work. `-`
/// (standard input or output) is never the same file as anything.
pub fn check_output<P: AsRef<Path>>(output: &Path, inputs: &[P]) -> Result<(), FormatError> {
    if output == Path::new("-") {
        return Ok(());
    }
    if let Target::Replace { path, .. } = target(output)? {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if !dir.is_dir() {
            return Err(refused(
                output,
                &format!("is in {}, which is not a directory", dir.display()),
            ));
        }
    }
    for input in inputs {
        let input = input.as_ref();
        if input == Path::new("-") {
            continue;
        }
        if same_file::is_same_file(output, input).unwrap_or(false) {
            return Err(FormatError::OutputIsInput {
                output: output.to_path_buf(),
                input: input.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// An `io::Error` from writing into `path`, as a [`FormatError`].
pub(crate) fn write_error(path: &Path) -> impl Fn(std::io::Error) -> FormatError + '_ {
    move |source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot write",
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_new(path: &Path) -> Result<(), FormatError> {
        write_text_atomic(path, "new")
    }

    #[test]
    fn a_failed_write_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        std::fs::write(&target, "old").unwrap();
        let result = write_atomic(&target, |w| {
            w.write_all(b"half of the new content").unwrap();
            Err(FormatError::UnknownKind {
                path: target.clone(),
                reason: "simulated failure".into(),
            })
        });
        assert!(result.is_err());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(leftovers.len(), 1, "temporary file was not removed");
    }

    #[test]
    fn a_successful_write_replaces_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        write_new(&target).unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
    }

    #[test]
    fn a_directory_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_new(dir.path()).unwrap_err();
        assert!(err.is_bad_input(), "{err}");
        assert!(err.to_string().contains("is a directory"), "{err}");
    }

    #[cfg(unix)]
    #[test]
    fn an_existing_file_keeps_its_mode_and_a_new_one_is_0644() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let private = dir.path().join("private.json");
        std::fs::write(&private, "old").unwrap();
        std::fs::set_permissions(&private, fs::Permissions::from_mode(0o600)).unwrap();
        write_new(&private).unwrap();
        let mode = fs::metadata(&private).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let fresh = dir.path().join("fresh.json");
        write_new(&fresh).unwrap();
        let mode = fs::metadata(&fresh).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o644);
    }

    #[cfg(unix)]
    #[test]
    fn a_symbolic_link_is_followed_and_stays_a_link() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.csv");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write_new(&link).unwrap();
        assert!(
            fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
        let dangling = dir.path().join("dangling.csv");
        std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
        let err = write_new(&dangling).unwrap_err();
        assert!(err.to_string().contains("points to nothing"), "{err}");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_is_written_into_not_replaced() {
        use std::io::Read;
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let status = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(status.success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                let mut text = String::new();
                std::fs::File::open(&fifo)
                    .unwrap()
                    .read_to_string(&mut text)
                    .unwrap();
                text
            })
        };
        write_new(&fifo).unwrap();
        assert_eq!(reader.join().unwrap(), "new");
        assert!(fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(
            leftovers.len(),
            1,
            "a temporary file was left beside the FIFO"
        );
    }

    #[test]
    fn an_output_that_is_an_input_is_refused_whatever_its_spelling() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("frames.csv");
        std::fs::write(&input, "data").unwrap();
        let other_spelling = dir.path().join(".").join("frames.csv");
        let err = check_output(&other_spelling, &[&input]).unwrap_err();
        assert!(err.is_bad_input());
        assert!(err.to_string().contains("same file as the input"), "{err}");
        #[cfg(unix)]
        {
            let hard = dir.path().join("hard.csv");
            std::fs::hard_link(&input, &hard).unwrap();
            assert!(check_output(&hard, &[&input]).is_err());
        }
        let other = dir.path().join("out.csv");
        check_output(&other, &[&input]).unwrap();
        std::fs::write(&other, "x").unwrap();
        check_output(&other, &[&input]).unwrap();
        check_output(Path::new("-"), &[Path::new("-")]).unwrap();
        let err = check_output(&dir.path().join("no/such/dir/out.csv"), &[&input]).unwrap_err();
        assert!(err.to_string().contains("not a directory"), "{err}");
    }
}
