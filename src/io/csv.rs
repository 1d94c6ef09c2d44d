//! Append-only CSV time series. Each row goes out in one `write_all` and is flushed,
//! so a run killed at any moment leaves every row already written intact.

use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

pub struct CsvWriter {
    path: PathBuf,
    file: File,
}

impl CsvWriter {
    /// Creates (truncates) the file and writes the header.
    pub fn create(path: &Path, header: &[&str]) -> Result<Self> {
        let mut file = File::create(path).map_err(|e| Error::io(path, e))?;
        file.write_all(format!("{}\n", header.join(",")).as_bytes())
            .map_err(|e| Error::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Reopens an existing file for appending after keeping only its header and the
    /// first `rows` data rows (a resumed run drops rows written after its checkpoint,
    /// and a partial last line from a kill).
    pub fn resume(path: &Path, rows: usize) -> Result<Self> {
        let kept: Vec<String> = {
            let f = File::open(path).map_err(|e| Error::io(path, e))?;
            BufReader::new(f)
                .lines()
                .take(rows + 1)
                .collect::<std::io::Result<_>>()
                .map_err(|e| Error::io(path, e))?
        };
        let mut text = kept.join("\n");
        text.push('\n');
        std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    pub fn row(&mut self, values: &[String]) -> Result<()> {
        let line = format!("{}\n", values.join(","));
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))?;
        self.file.flush().map_err(|e| Error::io(&self.path, e))
    }
}
