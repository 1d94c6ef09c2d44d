//! Append-only CSV time series. Each row goes out in one `write_all` and is flushed,
//! so a run killed at any moment leaves every row already written intact. The writer
//! keeps the length and fingerprint of what it wrote, so that a resumed run can tell
//! its own file from an emptied, cut or foreign one.

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// FNV-1a (64-bit) offset basis: the fingerprint of no bytes.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a (64-bit) of `bytes`, continuing from `state` ([`FNV_OFFSET`] to start). A cheap
/// fingerprint that tells one file (or one scene) from another or from its own
/// truncation; it is not a cryptographic hash and guards against accidents, not forgery.
pub fn fnv1a(state: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(state, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// How much a writer has written, and its fingerprint (kept in checkpoints).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CsvFingerprint {
    pub bytes: u64,
    pub fnv1a: u64,
}

pub struct CsvWriter {
    path: PathBuf,
    file: File,
    written: CsvFingerprint,
}

impl CsvWriter {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path, header: &[&str]) -> Result<Self> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer = Self {
            path: path.to_path_buf(),
            file,
            written: CsvFingerprint {
                bytes: 0,
                fnv1a: FNV_OFFSET,
            },
        };
        writer.write(&format!("{}\n", header.join(",")))?;
        Ok(writer)
    }

    /// Reopens a file to append to, after a checkpoint that had written its header and
    /// `rows` rows. With the checkpoint's fingerprint, the file must begin with exactly
    /// those bytes, and is cut back to them (rows written after the checkpoint are
    /// dropped: the run writes them again); anything else is an error. Checkpoints from
    /// before fingerprints give none: the file must then hold at least `rows` complete
    /// rows after its header, and is cut back to them. Returns the writer and, when it
    /// dropped bytes, a line saying so.
    pub fn resume(
        path: &Path,
        rows: usize,
        expected: Option<CsvFingerprint>,
    ) -> Result<(Self, Option<String>)> {
        let data = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let mismatch = |found: String| Error::Input {
            context: path.display().to_string(),
            message: format!(
                "does not match the checkpoint, which had written its header and {rows} rows \
                 {found}: the file was emptied, cut or replaced since. Restore it, or start \
                 the run again without --resume"
            ),
        };
        let keep = match expected {
            Some(fp) => {
                let n = fp.bytes as usize;
                if data.len() < n || fnv1a(FNV_OFFSET, &data[..n]) != fp.fnv1a {
                    return Err(mismatch(format!(
                        "({n} bytes, FNV-1a {:016x}); the file has {} bytes{}",
                        fp.fnv1a,
                        data.len(),
                        if data.len() >= n {
                            " that begin differently"
                        } else {
                            ""
                        }
                    )));
                }
                n
            }
            None => {
                // The end of the header and of `rows` rows: rows + 1 newlines.
                let ends: Vec<usize> = data
                    .iter()
                    .enumerate()
                    .filter(|(_, &b)| b == b'\n')
                    .map(|(k, _)| k + 1)
                    .take(rows + 1)
                    .collect();
                if ends.len() < rows + 1 {
                    return Err(mismatch(format!(
                        "; the file has {} complete rows",
                        ends.len().saturating_sub(1)
                    )));
                }
                ends[rows]
            }
        };
        let note = (data.len() > keep).then(|| {
            format!(
                "{}: dropped {} bytes written after the checkpoint (the run writes those rows again)",
                path.display(),
                data.len() - keep
            )
        });
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        file.set_len(keep as u64).map_err(|e| Error::io(path, e))?;
        drop(file);
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        let writer = Self {
            path: path.to_path_buf(),
            file,
            written: CsvFingerprint {
                bytes: keep as u64,
                fnv1a: fnv1a(FNV_OFFSET, &data[..keep]),
            },
        };
        Ok((writer, note))
    }

    pub fn row(&mut self, values: &[String]) -> Result<()> {
        self.write(&format!("{}\n", values.join(",")))
    }

    /// What the writer has written so far (the file's length and fingerprint).
    pub fn written(&self) -> CsvFingerprint {
        self.written
    }

    fn write(&mut self, line: &str) -> Result<()> {
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        self.written.bytes += line.len() as u64;
        self.written.fnv1a = fnv1a(self.written.fnv1a, line.as_bytes());
        self.file.flush().map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published FNV-1a 64 test vectors ("" and "a", "foobar").
    #[test]
    fn fnv1a_matches_the_reference_vectors() {
        assert_eq!(fnv1a(FNV_OFFSET, b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(FNV_OFFSET, b"foobar"), 0x85944171f73967e8);
    }
}
