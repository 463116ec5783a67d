//! A one-entry cache of a file read from disk, keyed by path, modification time and size: the
//! scene check and the renderer read a grid or a heightmap once, and a file replaced on disk is
//! read again.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;

type Entry<T> = (PathBuf, Option<SystemTime>, u64, Arc<T>);

/// The last file read, with what identifies its version.
pub(crate) struct FileCache<T>(Mutex<Option<Entry<T>>>);

impl<T> FileCache<T> {
    /// Empty.
    pub(crate) const fn new() -> Self {
        FileCache(Mutex::new(None))
    }

    /// The cached value when `path` is unchanged on disk, else `read(path)` (cached if it
    /// succeeds). `unreadable` turns a failed `stat` into the caller's error.
    pub(crate) fn get_or_read<E>(
        &self,
        path: &Path,
        unreadable: impl FnOnce(std::io::Error) -> E,
        read: impl FnOnce(&Path) -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        let meta = std::fs::metadata(path).map_err(unreadable)?;
        let (mtime, len) = (meta.modified().ok(), meta.len());
        if let Ok(c) = self.0.lock()
            && let Some((p, m, l, v)) = c.as_ref()
            && p == path
            && *m == mtime
            && *l == len
        {
            return Ok(v.clone());
        }
        let v = Arc::new(read(path)?);
        if let Ok(mut c) = self.0.lock() {
            *c = Some((path.to_path_buf(), mtime, len, v.clone()));
        }
        Ok(v)
    }
}
