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
/// a special file (device, FIFO) is written into directly. Inside [`write_together`] the rename
/// waits until every output of the set is written.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<(), FormatError>
where
    F: FnOnce(&mut dyn Write) -> Result<(), FormatError>,
{
    write_atomic_with(path, write)
}

/// [`write_atomic`] for a `write` that fails with the caller's own error `E` (any error a
/// [`FormatError`] converts into, such as `anyhow::Error`) and returns a value: on `Err` the
/// temporary file is removed, `path` is untouched and the error is returned as it was.
pub fn write_atomic_with<T, E, F>(path: &Path, write: F) -> Result<T, E>
where
    E: From<FormatError>,
    F: FnOnce(&mut dyn Write) -> Result<T, E>,
{
    write_atomic_file_with(path, |out| write(out))
}

/// [`write_atomic_with`] whose `write` gets the buffered file itself (the temporary file, or
/// the special file written in place): a writer that streams a large output may hand it to
/// another thread (it is `Send`) and sync what it has written as it goes
/// ([`sync_written`]), so that the final sync before the rename has little left to do.
pub(crate) fn write_atomic_file_with<T, E, F>(path: &Path, write: F) -> Result<T, E>
where
    E: From<FormatError>,
    F: FnOnce(&mut BufWriter<fs::File>) -> Result<T, E>,
{
    let (path, permissions) = match target(path)? {
        Target::Special => {
            let file = OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(io_error(path, "cannot open for writing"))?;
            let mut out = BufWriter::new(file);
            let value = write(&mut out)?;
            out.flush().map_err(io_error(path, "cannot write"))?;
            return Ok(value);
        }
        Target::Replace { path, permissions } => (path, permissions),
    };
    let (staged, value) = stage(&path, permissions, write)?;
    STAGING.with(|set| match set.borrow_mut().as_mut() {
        Some(set) => {
            set.push(staged);
            Ok(())
        }
        None => staged.commit(),
    })?;
    Ok(value)
}

/// A complete temporary file waiting to be renamed onto its target.
struct Staged {
    /// Always `Some` until committed.
    tmp: Option<tempfile::TempPath>,
    target: PathBuf,
}

impl Staged {
    fn commit(mut self) -> Result<(), FormatError> {
        let Some(tmp) = self.tmp.take() else {
            return Ok(());
        };
        unregister(&tmp);
        tmp.persist(&self.target)
            .map(|_| ())
            .map_err(|e| io_error(&self.target, "cannot rename the temporary file onto")(e.error))
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        // The temporary file itself is removed by `TempPath`'s own drop.
        if let Some(tmp) = &self.tmp {
            unregister(tmp);
        }
    }
}

/// Writes a complete temporary file for `path` (registered for [`remove_temporary_files`]).
fn stage<T, E, F>(
    path: &Path,
    permissions: Option<fs::Permissions>,
    write: F,
) -> Result<(Staged, T), E>
where
    E: From<FormatError>,
    F: FnOnce(&mut BufWriter<fs::File>) -> Result<T, E>,
{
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
    let (file, tmp) = tmp.into_parts();
    register(&tmp);
    let staged = Staged {
        tmp: Some(tmp),
        target: path.to_path_buf(),
    };
    let mut out = BufWriter::new(file);
    let value = write(&mut out)?;
    out.flush().map_err(io_error(path, "cannot write"))?;
    let file = out
        .into_inner()
        .map_err(|e| io_error(path, "cannot write")(e.into_error()))?;
    file.sync_all().map_err(io_error(path, "cannot sync"))?;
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
        file.set_permissions(p)
            .map_err(io_error(path, "cannot set the permissions of"))?;
    }
    Ok((staged, value))
}

/// Flushes `out` and, when it is a regular file (a temporary file of [`write_atomic_file_with`],
/// not a pipe or a device), syncs its data to the disk: for a streaming writer, every few tens
/// of megabytes, so that the sync before the rename does not wait for the whole file.
pub(crate) fn sync_written(out: &mut BufWriter<fs::File>) -> std::io::Result<()> {
    out.flush()?;
    let file = out.get_ref();
    if file.metadata()?.is_file() {
        file.sync_data()?;
    }
    Ok(())
}

thread_local! {
    /// The outputs staged by the [`write_together`] running on this thread, if any.
    static STAGING: std::cell::RefCell<Option<Vec<Staged>>> = const { std::cell::RefCell::new(None) };
}

/// Writes a set of outputs as one unit: every [`write_atomic`] that `write` makes (on this
/// thread, through any writer of this crate) goes to its temporary file, and the files are
/// renamed into place one after the other only when `write` has succeeded, so an error or an
/// interruption during the work leaves the old set as it was, never a new file beside old ones.
/// (The renames themselves take microseconds; a crash between two of them is the one window.)
pub fn write_together<T, E>(write: impl FnOnce() -> Result<T, E>) -> Result<T, E>
where
    E: From<FormatError>,
{
    let outer = STAGING.with(|set| set.borrow_mut().replace(Vec::new()));
    let result = write();
    let staged = STAGING.with(|set| std::mem::replace(&mut *set.borrow_mut(), outer));
    let value = result?;
    for s in staged.unwrap_or_default() {
        STAGING.with(|set| match set.borrow_mut().as_mut() {
            // Nested: the enclosing set commits.
            Some(outer) => {
                outer.push(s);
                Ok(())
            }
            None => s.commit(),
        })?;
    }
    Ok(value)
}

/// The temporary files being written, for [`remove_temporary_files`].
static IN_FLIGHT: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn register(tmp: &Path) {
    if let Ok(mut v) = IN_FLIGHT.lock() {
        v.push(tmp.to_path_buf());
    }
}

fn unregister(tmp: &Path) {
    if let Ok(mut v) = IN_FLIGHT.lock()
        && let Some(i) = v.iter().position(|p| p == tmp)
    {
        v.swap_remove(i);
    }
}

/// Removes every temporary file still being written, for a process that is about to exit: what
/// the binary's SIGINT/SIGTERM/SIGHUP handler calls, so an interrupted run leaves no
/// `.NAME.XXXXXX.tmp` behind. From then on any thread that starts or finishes an output waits
/// forever (the registry stays locked), so no new temporary file appears and no output is
/// renamed into place before the exit. SIGKILL cannot be caught: after it a hidden temporary
/// file may remain, never mistaken for an output. Returns how many files were removed.
pub fn remove_temporary_files() -> usize {
    let mut guard = match IN_FLIGHT.lock() {
        Ok(g) => g,
        Err(poisoned) => poisoned.into_inner(),
    };
    let n = guard.iter().filter(|p| fs::remove_file(p).is_ok()).count();
    guard.clear();
    std::mem::forget(guard);
    n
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

/// An `io::Error` from writing into `path`, as a [`FormatError`] ("cannot write"): the error
/// map of a writer handed to [`write_atomic`].
pub fn write_error(path: &Path) -> impl Fn(std::io::Error) -> FormatError + '_ {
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
    fn a_set_written_together_lands_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("frames.csv"), dir.path().join("study.toml"));
        std::fs::write(&a, "old a").unwrap();
        std::fs::write(&b, "old b").unwrap();
        // The second write fails: neither file changes, no temporary file is left.
        let result: Result<(), FormatError> = write_together(|| {
            write_text_atomic(&a, "new a")?;
            assert_eq!(
                std::fs::read_to_string(&a).unwrap(),
                "old a",
                "renamed too early"
            );
            write_atomic(&b, |_| {
                Err(FormatError::UnknownKind {
                    path: b.clone(),
                    reason: "simulated failure".into(),
                })
            })
        });
        assert!(result.is_err());
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "old b");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        // Both succeed: both land.
        write_together(|| {
            write_text_atomic(&a, "new a")?;
            write_text_atomic(&b, "new b")
        })
        .unwrap();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "new a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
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
