//! Reading and writing numpy files with errors that name the file and what is wrong with it.

use std::fs::File;
use std::path::Path;

use ndarray::{Array, Dimension};
use ndarray_npy::{
    NpzReader, NpzWriter, ReadNpyError, ReadNpzError, ReadableElement, WritableElement,
};

use crate::error::{Error, IoContext, Result};

/// Reads a `.npy` file of element type `A` and dimension `D`, with a one-line error naming the file,
/// the dtype or the number of dimensions expected.
pub fn read_npy<A: ReadableElement, D: Dimension>(path: &Path, dtype: &str) -> Result<Array<A, D>> {
    let file = File::open(path)
        .map_err(|e| Error::Input(format!("cannot open {}: {e}", path.display())))?;
    <Array<A, D> as ndarray_npy::ReadNpyExt>::read_npy(file).map_err(|e| {
        let what = match e {
            ReadNpyError::WrongDescriptor(descr) => {
                format!("expected dtype {dtype}, found {descr}")
            }
            ReadNpyError::WrongNdim(expected, found) => format!(
                "expected a {}-D array, found a {found}-D array",
                expected.map_or("?".to_string(), |d| d.to_string())
            ),
            other => format!("not a readable .npy file ({other})"),
        };
        Error::Input(format!("{}: {what}", path.display()))
    })
}

/// Writes named arrays into an uncompressed `.npz` file.
pub struct Npz {
    writer: NpzWriter<File>,
    path: std::path::PathBuf,
}

impl Npz {
    pub fn create(path: &Path) -> Result<Self> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).at(parent)?;
        }
        Ok(Self {
            writer: NpzWriter::new(File::create(path).at(path)?),
            path: path.to_path_buf(),
        })
    }

    pub fn add<A: WritableElement, D: Dimension>(
        &mut self,
        name: &str,
        array: &Array<A, D>,
    ) -> Result<()> {
        self.writer
            .add_array(name, array)
            .map_err(|e| Error::Input(format!("{}: writing `{name}`: {e}", self.path.display())))
    }

    pub fn finish(self) -> Result<()> {
        self.writer
            .finish()
            .map(|_| ())
            .map_err(|e| Error::Input(format!("{}: {e}", self.path.display())))
    }
}

/// An `.npz` file open for reading; `get` names the file and the array in its errors.
pub struct NpzFile {
    reader: NpzReader<File>,
    path: std::path::PathBuf,
}

/// Opens an `.npz` file.
pub fn read_npz(path: &Path) -> Result<NpzFile> {
    let file = File::open(path)
        .map_err(|e| Error::Input(format!("cannot open {}: {e}", path.display())))?;
    let reader = NpzReader::new(file).map_err(|e| {
        Error::Input(format!(
            "{}: not a readable .npz file ({e})",
            path.display()
        ))
    })?;
    Ok(NpzFile {
        reader,
        path: path.to_path_buf(),
    })
}

impl NpzFile {
    /// The names of the arrays in the file.
    pub fn names(&mut self) -> Result<Vec<String>> {
        self.reader
            .names()
            .map_err(|e| Error::Input(format!("{}: {e}", self.path.display())))
    }

    /// Reads array `name` (numpy writes it as `name.npy` inside the archive).
    pub fn get<A: ReadableElement, D: Dimension>(&mut self, name: &str) -> Result<Array<A, D>> {
        let result = self.reader.by_name(name).or_else(|e| match e {
            ReadNpzError::Zip(_) => self.reader.by_name(&format!("{name}.npy")),
            other => Err(other),
        });
        result.map_err(|e| {
            let what = match e {
                ReadNpzError::Zip(_) => {
                    let known = self.reader.names().unwrap_or_default().join(", ");
                    format!("no array `{name}` (it holds: {known})")
                }
                ReadNpzError::Npy(ReadNpyError::WrongDescriptor(d)) => {
                    format!("array `{name}` has the wrong dtype ({d})")
                }
                ReadNpzError::Npy(ReadNpyError::WrongNdim(_, found)) => {
                    format!("array `{name}` has the wrong number of dimensions ({found})")
                }
                other => format!("array `{name}`: {other}"),
            };
            Error::Input(format!("{}: {what}", self.path.display()))
        })
    }
}
