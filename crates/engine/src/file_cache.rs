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
