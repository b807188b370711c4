//! Safe unpacking of an FMU (zip) archive into a private directory.
//!
//! An FMU comes from elsewhere and is executed, but unpacking it must not be
//! able to write outside its directory or fill the disk. Every entry name is
//! checked before anything is written (absolute paths, `..`, symlinks), the
//! declared sizes are summed before extraction, and the bytes actually
//! decompressed are counted again during extraction (declared sizes can lie).

use std::fs;
use std::io::{self, Read, Write};
use std::path::{Component, Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::Fmi2Error;

/// Limits applied when opening an FMU, and where it is unpacked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OpenOptions {
    /// Largest total unpacked size accepted (default 1 GiB); also the
    /// largest archive file read into memory for a cached unpack.
    pub max_unpacked_bytes: u64,
    /// Largest number of entries accepted (default 100 000).
    pub max_entries: usize,
    /// Unpack into this cache, once per archive content (keyed by its
    /// SHA-256, see [`crate::unpack_cache`]), instead of a private
    /// temporary directory per [`crate::Fmu`]: repeated opens skip the
    /// extraction and a crashed process leaves nothing of its own behind.
    pub unpack_cache: Option<PathBuf>,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions {
            max_unpacked_bytes: 1 << 30,
            max_entries: 100_000,
            unpack_cache: None,
        }
    }
}

const S_IFMT: u32 = 0o170_000;
const S_IFLNK: u32 = 0o120_000;

/// Checks an entry name and turns it into a relative path made only of
/// normal components.
fn checked_relative_path(name: &str) -> Result<PathBuf, Fmi2Error> {
    let entry = || name.to_string();
    if name.contains('\0') {
        return Err(Fmi2Error::InvalidEntryName {
            entry: name.replace('\0', "\\0"),
            reason: "contains a NUL byte".into(),
        });
    }
    // Zip names use '/', but archives made on Windows sometimes use '\'.
    let bytes = name.as_bytes();
    let drive_letter = bytes.len() >= 2 && bytes[0].is_ascii_alphabetic() && bytes[1] == b':';
    if name.starts_with('/') || name.starts_with('\\') || drive_letter {
        return Err(Fmi2Error::AbsolutePathEntry { entry: entry() });
    }
    let mut out = PathBuf::new();
    for part in name.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => return Err(Fmi2Error::ParentDirEntry { entry: entry() }),
            normal => {
                // Belt and braces: the OS must see exactly one normal component.
                let mut comps = Path::new(normal).components();
                match (comps.next(), comps.next()) {
                    (Some(Component::Normal(_)), None) => out.push(normal),
                    _ => {
                        return Err(Fmi2Error::InvalidEntryName {
                            entry: entry(),
                            reason: format!("component '{normal}' is not a plain name"),
                        })
                    }
                }
            }
        }
    }
    Ok(out)
}

/// Copies at most `budget` bytes; errors if the reader has more.
fn copy_limited(
    reader: &mut impl Read,
    writer: &mut impl Write,
    budget: u64,
) -> io::Result<Option<u64>> {
    let mut limited = reader.take(budget.saturating_add(1));
    let copied = io::copy(&mut limited, writer)?;
    if copied > budget {
        Ok(None)
    } else {
        Ok(Some(copied))
    }
}

/// An archive read without unpacking anything: its entry names and the
/// bytes of `modelDescription.xml`.
#[derive(Debug, Clone)]
pub(crate) struct Listing {
    /// Every entry name as stored (after the safety checks), each once.
    pub entries: Vec<String>,
    /// `modelDescription.xml` at the root, if present.
    pub model_description: Option<Vec<u8>>,
    /// Names stored more than once with the same bytes.
    pub identical_duplicates: Vec<String>,
}

/// Refuses anything but a regular file (through links), before opening:
/// opening a FIFO would block, a device would be read forever.
pub(crate) fn check_regular(archive: &Path) -> Result<fs::Metadata, Fmi2Error> {
    let meta = fs::metadata(archive).map_err(|source| Fmi2Error::Io {
        path: archive.to_path_buf(),
        source,
    })?;
    if !meta.is_file() {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        let kind = if t.is_dir() {
            "a directory"
        } else if t.is_fifo() {
            "a FIFO (named pipe)"
        } else if t.is_socket() {
            "a socket"
        } else if t.is_char_device() || t.is_block_device() {
            "a device node"
        } else {
            "a special file"
        };
        return Err(Fmi2Error::NotAZip {
            path: archive.to_path_buf(),
            reason: format!("{kind}, not a regular file"),
        });
    }
    Ok(meta)
}

fn open_zip(archive: &Path) -> Result<OpenedZip<io::BufReader<fs::File>>, Fmi2Error> {
    check_regular(archive)?;
    let file = fs::File::open(archive).map_err(|source| Fmi2Error::Io {
        path: archive.to_path_buf(),
        source,
    })?;
    zip_of(archive, io::BufReader::new(file))
}

/// An opened archive and the names it holds more than one identical copy
/// of (see [`duplicates_in_central_directory`]).
pub(crate) struct OpenedZip<R> {
    pub zip: zip::ZipArchive<R>,
    /// Entry names stored more than once with the same bytes (each once).
    pub identical_duplicates: Vec<String>,
}

/// The zip directory of `reader` (the bytes of `archive`).
pub(crate) fn zip_of<R: Read + io::Seek>(
    archive: &Path,
    mut reader: R,
) -> Result<OpenedZip<R>, Fmi2Error> {
    // The zip crate keys its directory by name, so a second entry of the
    // same name would vanish from it: look in the raw directory first.
    let identical_duplicates = duplicates_in_central_directory(&mut reader).map_err(|entry| {
        Fmi2Error::InvalidEntryName {
            entry,
            reason: "duplicate entry name (the copies differ)".into(),
        }
    })?;
    for name in &identical_duplicates {
        log::debug!(
            target: "fmi2::archive",
            "{}: entry '{name}' is stored more than once, with the same bytes; one copy is used",
            archive.display()
        );
    }
    let zip = zip::ZipArchive::new(reader).map_err(|e| Fmi2Error::NotAZip {
        path: archive.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(OpenedZip {
        zip,
        identical_duplicates,
    })
}

/// One file header of the central directory, as far as duplicates are
/// compared.
struct RawEntry<'d> {
    name: &'d [u8],
    method: u16,
    crc: u32,
    compressed: u32,
    uncompressed: u32,
    /// Where the local header starts.
    offset: u32,
}

/// The names that occur more than once in the archive's central directory,
/// read from the raw bytes (the end-of-central-directory record, then every
/// file header): `Ok` with the names whose copies are identical (the same
/// compression method, CRC, sizes and stored bytes: harmless, as some FMU
/// build tools write them), `Err` with the first name whose copies differ
/// (which copy would be used is a matter of implementation). Nothing for
/// what this cannot read (a ZIP64 directory, a damaged one): the zip crate
/// reports those. The reader is left at the start.
fn duplicates_in_central_directory<R: Read + io::Seek>(
    reader: &mut R,
) -> Result<Vec<String>, String> {
    const EOCD: &[u8] = b"PK\x05\x06";
    const FILE_HEADER: &[u8] = b"PK\x01\x02";
    let u16_at = |b: &[u8], i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
    let u32_at = |b: &[u8], i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let found = (|| -> Option<Result<Vec<String>, String>> {
        let len = reader.seek(io::SeekFrom::End(0)).ok()?;
        // The record (22 bytes) and a comment of at most 64 KiB.
        let tail_len = len.min(22 + 65_535);
        reader.seek(io::SeekFrom::Start(len - tail_len)).ok()?;
        let mut tail = vec![0; tail_len as usize];
        reader.read_exact(&mut tail).ok()?;
        let at = tail.windows(4).rposition(|w| w == EOCD)?;
        let record = tail.get(at..at + 22)?;
        let (size, offset) = (u32_at(record, 12), u32_at(record, 16));
        if size == u32::MAX || offset == u32::MAX || u64::from(offset) + u64::from(size) > len {
            return None;
        }
        reader.seek(io::SeekFrom::Start(offset.into())).ok()?;
        let mut dir = vec![0; size as usize];
        reader.read_exact(&mut dir).ok()?;
        let mut first: std::collections::HashMap<&[u8], RawEntry<'_>> =
            std::collections::HashMap::new();
        let mut identical: Vec<String> = Vec::new();
        let mut i = 0;
        while i + 46 <= dir.len() && &dir[i..i + 4] == FILE_HEADER {
            let (n, m, k) = (
                usize::from(u16_at(&dir, i + 28)),
                usize::from(u16_at(&dir, i + 30)),
                usize::from(u16_at(&dir, i + 32)),
            );
            let entry = RawEntry {
                name: dir.get(i + 46..i + 46 + n)?,
                method: u16_at(&dir, i + 10),
                crc: u32_at(&dir, i + 16),
                compressed: u32_at(&dir, i + 20),
                uncompressed: u32_at(&dir, i + 24),
                offset: u32_at(&dir, i + 42),
            };
            i += 46 + n + m + k;
            if entry.name.ends_with(b"/") {
                continue;
            }
            let Some(earlier) = first.get(entry.name) else {
                first.insert(entry.name, entry);
                continue;
            };
            let name = String::from_utf8_lossy(entry.name).into_owned();
            let same_header = (
                earlier.method,
                earlier.crc,
                earlier.compressed,
                earlier.uncompressed,
            ) == (
                entry.method,
                entry.crc,
                entry.compressed,
                entry.uncompressed,
            );
            // ZIP64 sizes live elsewhere: not compared, so not trusted.
            let zip64 = entry.compressed == u32::MAX || entry.uncompressed == u32::MAX;
            if !same_header
                || zip64
                || !same_stored_bytes(reader, earlier.offset, entry.offset, entry.compressed)
            {
                return Some(Err(name));
            }
            if !identical.contains(&name) {
                identical.push(name);
            }
        }
        Some(Ok(identical))
    })();
    let _ = reader.seek(io::SeekFrom::Start(0));
    found.unwrap_or(Ok(Vec::new()))
}

/// Whether the entries whose local headers start at `a` and `b` store the
/// same `len` bytes (false when either cannot be read).
fn same_stored_bytes<R: Read + io::Seek>(reader: &mut R, a: u32, b: u32, len: u32) -> bool {
    let data_start = |reader: &mut R, header: u32| -> Option<u64> {
        let mut local = [0u8; 30];
        reader.seek(io::SeekFrom::Start(header.into())).ok()?;
        reader.read_exact(&mut local).ok()?;
        if &local[..4] != b"PK\x03\x04" {
            return None;
        }
        let n = u64::from(u16::from_le_bytes([local[26], local[27]]));
        let m = u64::from(u16::from_le_bytes([local[28], local[29]]));
        Some(u64::from(header) + 30 + n + m)
    };
    let (Some(a), Some(b)) = (data_start(reader, a), data_start(reader, b)) else {
        return false;
    };
    if a == b {
        return true;
    }
    let (mut left, mut right) = (vec![0u8; 64 * 1024], vec![0u8; 64 * 1024]);
    let mut done: u64 = 0;
    while done < u64::from(len) {
        let chunk = (u64::from(len) - done).min(left.len() as u64) as usize;
        let mut read = |at: u64, buf: &mut [u8]| {
            reader.seek(io::SeekFrom::Start(at + done)).is_ok() && reader.read_exact(buf).is_ok()
        };
        if !read(a, &mut left[..chunk])
            || !read(b, &mut right[..chunk])
            || left[..chunk] != right[..chunk]
        {
            return false;
        }
        done += chunk as u64;
    }
    true
}

/// Pass 1 of unpacking (and all of inspecting): every name checked, links
/// rejected, duplicates rejected, declared sizes summed against the limit.
fn plan_entries<R: Read + io::Seek>(
    zip: &mut zip::ZipArchive<R>,
    options: &OpenOptions,
) -> Result<Vec<(String, PathBuf, bool)>, Fmi2Error> {
    if zip.len() > options.max_entries {
        return Err(Fmi2Error::TooManyEntries {
            count: zip.len(),
            limit: options.max_entries,
        });
    }
    let mut plan = Vec::with_capacity(zip.len());
    let mut seen = std::collections::HashSet::with_capacity(zip.len());
    let mut declared: u64 = 0;
    for i in 0..zip.len() {
        let entry = zip.by_index_raw(i).map_err(|e| Fmi2Error::CorruptEntry {
            entry: format!("#{i}"),
            reason: e.to_string(),
        })?;
        let name = String::from_utf8_lossy(entry.name_raw()).into_owned();
        let relative = checked_relative_path(&name)?;
        if entry
            .unix_mode()
            .is_some_and(|mode| mode & S_IFMT == S_IFLNK)
        {
            return Err(Fmi2Error::SymlinkEntry { entry: name });
        }
        let is_dir = entry.is_dir();
        if !is_dir && !relative.as_os_str().is_empty() && !seen.insert(relative.clone()) {
            return Err(Fmi2Error::InvalidEntryName {
                entry: name,
                reason: "duplicate entry name".into(),
            });
        }
        declared = declared.saturating_add(entry.size());
        if declared > options.max_unpacked_bytes {
            return Err(Fmi2Error::TooLarge {
                entry: name,
                size: declared,
                limit: options.max_unpacked_bytes,
            });
        }
        plan.push((name, relative, is_dir));
    }
    Ok(plan)
}

/// Reads the entry list and `modelDescription.xml` of `archive` without
/// writing anything or loading any code (for `fmu info` and `fmu validate`).
pub(crate) fn inspect(archive: &Path, options: &OpenOptions) -> Result<Listing, Fmi2Error> {
    let OpenedZip {
        mut zip,
        identical_duplicates,
    } = open_zip(archive)?;
    let plan = plan_entries(&mut zip, options)?;
    let mut model_description = None;
    for (i, (name, relative, is_dir)) in plan.iter().enumerate() {
        if !*is_dir && relative == Path::new("modelDescription.xml") {
            let mut entry = zip.by_index(i).map_err(|e| Fmi2Error::CorruptEntry {
                entry: name.clone(),
                reason: e.to_string(),
            })?;
            let mut bytes = Vec::new();
            match copy_limited(&mut entry, &mut bytes, options.max_unpacked_bytes) {
                Ok(Some(_)) => model_description = Some(bytes),
                Ok(None) => {
                    return Err(Fmi2Error::TooLarge {
                        entry: name.clone(),
                        size: options.max_unpacked_bytes.saturating_add(1),
                        limit: options.max_unpacked_bytes,
                    })
                }
                Err(e) => {
                    return Err(Fmi2Error::CorruptEntry {
                        entry: name.clone(),
                        reason: e.to_string(),
                    })
                }
            }
        }
    }
    Ok(Listing {
        entries: plan.into_iter().map(|(name, _, _)| name).collect(),
        model_description,
        identical_duplicates,
    })
}

/// Unpacks `archive` into `dest` (which must exist and be empty).
pub(crate) fn unpack(
    archive: &Path,
    dest: &Path,
    options: &OpenOptions,
) -> Result<Vec<UnpackedFile>, Fmi2Error> {
    unpack_zip(&mut open_zip(archive)?.zip, dest, options)
}

/// A file written by [`unpack_zip`]: what the unpack cache's manifest
/// records of it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct UnpackedFile {
    /// Relative to the unpack directory, plain components only.
    pub path: PathBuf,
    /// Bytes written.
    pub size: u64,
    /// SHA-256 of those bytes.
    pub sha256: [u8; 32],
}

/// A writer that hashes what goes through it.
struct Hashing<W> {
    inner: W,
    hasher: Sha256,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Unpacks an opened archive into `dest` (which must exist and be empty);
/// returns every file written, with its size and SHA-256.
pub(crate) fn unpack_zip<R: Read + io::Seek>(
    zip: &mut zip::ZipArchive<R>,
    dest: &Path,
    options: &OpenOptions,
) -> Result<Vec<UnpackedFile>, Fmi2Error> {
    let plan = plan_entries(zip, options)?;

    // Pass 2: extract, counting the bytes really produced.
    let mut written: u64 = 0;
    let mut files = Vec::with_capacity(plan.len());
    for (i, (name, relative, is_dir)) in plan.into_iter().enumerate() {
        let target = dest.join(&relative);
        let io_err = |source| Fmi2Error::Io {
            path: target.clone(),
            source,
        };
        if is_dir || relative.as_os_str().is_empty() {
            fs::create_dir_all(&target).map_err(io_err)?;
            continue;
        }
        if let Some(parent) = target.parent() {
            fs::create_dir_all(parent).map_err(io_err)?;
        }
        let mut entry = zip.by_index(i).map_err(|e| Fmi2Error::CorruptEntry {
            entry: name.clone(),
            reason: e.to_string(),
        })?;
        // `create_new`: two entries with one name must not silently overwrite.
        let out = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&target)
            .map_err(|e| {
                if e.kind() == io::ErrorKind::AlreadyExists {
                    Fmi2Error::InvalidEntryName {
                        entry: name.clone(),
                        reason: "duplicate entry name".into(),
                    }
                } else {
                    io_err(e)
                }
            })?;
        let mut out = Hashing {
            inner: io::BufWriter::new(out),
            hasher: Sha256::new(),
        };
        let budget = options.max_unpacked_bytes - written;
        let size = match copy_limited(&mut entry, &mut out, budget) {
            Ok(Some(n)) => n,
            Ok(None) => {
                return Err(Fmi2Error::TooLarge {
                    entry: name,
                    size: written.saturating_add(budget).saturating_add(1),
                    limit: options.max_unpacked_bytes,
                })
            }
            Err(e) => {
                return Err(Fmi2Error::CorruptEntry {
                    entry: name,
                    reason: e.to_string(),
                })
            }
        };
        written += size;
        out.flush().map_err(io_err)?;
        files.push(UnpackedFile {
            path: relative,
            size,
            sha256: out.hasher.finalize().into(),
        });
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_relative_names_are_accepted() {
        assert_eq!(
            checked_relative_path("binaries/linux64/m.so").unwrap(),
            PathBuf::from("binaries/linux64/m.so")
        );
        assert_eq!(
            checked_relative_path("./resources//a.txt").unwrap(),
            PathBuf::from("resources/a.txt")
        );
    }

    #[test]
    fn absolute_and_drive_names_are_rejected() {
        for name in ["/etc/passwd", "\\evil", "C:/x", "c:\\x"] {
            assert!(
                matches!(
                    checked_relative_path(name),
                    Err(Fmi2Error::AbsolutePathEntry { .. })
                ),
                "{name}"
            );
        }
    }

    #[test]
    fn parent_components_are_rejected_with_either_separator() {
        for name in ["../x", "a/../../x", "a\\..\\x", "resources/.."] {
            assert!(
                matches!(
                    checked_relative_path(name),
                    Err(Fmi2Error::ParentDirEntry { .. })
                ),
                "{name}"
            );
        }
    }

    #[test]
    fn nul_bytes_are_rejected() {
        assert!(matches!(
            checked_relative_path("a\0b"),
            Err(Fmi2Error::InvalidEntryName { .. })
        ));
    }

    #[test]
    fn copy_limited_stops_one_byte_past_the_budget() {
        let data = [7u8; 100];
        let mut sink = Vec::new();
        assert_eq!(
            copy_limited(&mut &data[..], &mut sink, 100).unwrap(),
            Some(100)
        );
        let mut sink = Vec::new();
        assert_eq!(copy_limited(&mut &data[..], &mut sink, 99).unwrap(), None);
        assert_eq!(sink.len(), 100);
    }
}
