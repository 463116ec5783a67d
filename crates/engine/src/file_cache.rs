//! A one-entry cache of a file read from disk, keyed by path, modification time and size: the
//! scene check and the renderer read a grid or a heightmap once, and a file replaced on disk is
//! read again.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

type Entry<T, K> = (PathBuf, Option<SystemTime>, u64, K, Arc<T>);

/// The last file read, with what identifies its version and the key `K` of how it was read.
pub(crate) struct FileCache<T, K = ()>(Mutex<Option<Entry<T, K>>>);

impl<T> FileCache<T> {
    /// The cached value when `path` is unchanged on disk, else `read(path)` (cached if it
    /// succeeds). `unreadable` turns a failed `stat` into the caller's error.
    pub(crate) fn get_or_read<E>(
        &self,
        path: &Path,
        unreadable: impl FnOnce(std::io::Error) -> E,
        read: impl FnOnce(&Path) -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        self.get_or_read_keyed(path, (), unreadable, read)
    }
}

impl<T, K: PartialEq> FileCache<T, K> {
    /// Empty.
    pub(crate) const fn new() -> Self {
        FileCache(Mutex::new(None))
    }

    /// As `get_or_read`, for a file read with options `key`: another key reads it again.
    pub(crate) fn get_or_read_keyed<E>(
        &self,
        path: &Path,
        key: K,
        unreadable: impl FnOnce(std::io::Error) -> E,
        read: impl FnOnce(&Path) -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        let meta = std::fs::metadata(path).map_err(unreadable)?;
        let (mtime, len) = (meta.modified().ok(), meta.len());
        if let Ok(c) = self.0.lock()
            && let Some((p, m, l, k, v)) = c.as_ref()
            && p == path
            && *k == key
            && *m == mtime
            && *l == len
        {
            return Ok(v.clone());
        }
        let v = Arc::new(read(path)?);
        if let Ok(mut c) = self.0.lock() {
            *c = Some((path.to_path_buf(), mtime, len, key, v.clone()));
        }
        Ok(v)
    }
}

/// A value kept in a file between processes: `decode` of the file at `path` when it reads and
/// passes, else `make()`, written there atomically with `encode` (`what` names it in the log).
/// A file that is missing, unreadable or refused is made again; one that cannot be written
/// leaves a warning and the value made.
pub(crate) fn read_or_make<T>(
    path: &Path,
    what: &str,
    decode: impl FnOnce(&[u8]) -> Result<T, String>,
    make: impl FnOnce() -> T,
    encode: impl FnOnce(&T) -> Vec<u8>,
) -> T {
    match std::fs::read(path) {
        Ok(bytes) => match decode(&bytes) {
            Ok(v) => {
                log::debug!("{what} read from {}", path.display());
                return v;
            }
            Err(why) => log::info!("{}: {why}; made again", path.display()),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => log::info!("{}: {e}; made again", path.display()),
    }
    let v = make();
    let stored = path
        .parent()
        .map_or(Ok(()), std::fs::create_dir_all)
        .map_err(|e| e.to_string())
        .and_then(|()| {
            crate::output::write_atomic(path, |w| {
                std::io::Write::write_all(w, &encode(&v))?;
                Ok(())
            })
            .map_err(|e| e.to_string())
        });
    if let Err(e) = stored {
        log::warn!("{what} not cached in {}: {e}", path.display());
    }
    v
}
