//! Reading and writing numpy files with errors that name the file and what is wrong with it, and
//! writing files and directories so that an interruption or a full disk never destroys a good one.
//!
//! Every size that a file declares (an `.npy` header's shape, an `.npz` member's length) is checked
//! against the bytes that really back it, and against the memory available, *before* anything is
//! allocated: a 169-byte file claiming 10¹² values is a one-line error, not an aborted process.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use ndarray::{Array, Dimension};
use ndarray_npy::npy::header::Header;
use ndarray_npy::{NpzWriter, ReadNpyError, ReadNpyExt, ReadableElement, WritableElement};
use serde::{Deserialize, Serialize};
use zip::{CompressionMethod, ZipArchive};

use crate::error::{Error, IoContext, Result};

/// Deflate cannot expand data more than about 1032:1 (zlib's documented limit). An `.npz` member
/// whose declared length exceeds this many times its compressed length (plus
/// [`DEFLATE_SLACK`]) is corrupt, and is refused before its declared length is allocated.
pub const MAX_DEFLATE_RATIO: u64 = 1032;
/// Bytes a tiny deflate stream may exceed [`MAX_DEFLATE_RATIO`] by (its block headers).
pub const DEFLATE_SLACK: u64 = 1024;

/// Collapses the lines of a message (some libraries' errors span several) into one.
pub fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A zip error in one line, with the I/O error behind it (the crate prints only "i/o error").
fn zip_error(e: &zip::result::ZipError) -> String {
    match e {
        zip::result::ZipError::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            "the data ends early: the file is truncated or its offsets are corrupt".into()
        }
        zip::result::ZipError::Io(io) => one_line(&io.to_string()),
        other => one_line(&other.to_string()),
    }
}

/// Bytes of memory this process may still allocate: Linux's `MemAvailable` (None where unknown).
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// `bytes` as a short human-readable size (`4.0 TB`, `41 bytes`).
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [(&str, f64); 4] = [("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)];
    for (unit, size) in UNITS {
        if bytes as f64 >= size {
            return format!("{:.1} {unit}", bytes as f64 / size);
        }
    }
    format!("{bytes} bytes")
}

/// Refuses to allocate `bytes` for `what` when they exceed the memory available: a clear error
/// instead of an abort ("memory allocation failed") or the kernel's OOM killer.
pub fn check_memory(what: &str, bytes: u64) -> Result<()> {
    match available_memory() {
        Some(avail) if bytes > avail => Err(Error::Input(format!(
            "{what}: reading it needs {} of memory, but only {} is available",
            human_bytes(bytes),
            human_bytes(avail)
        ))),
        _ => Ok(()),
    }
}

/// Why `path` cannot be opened as an input file or directory, in words: it does not exist, is a
/// dangling symbolic link or a symbolic-link loop, or cannot be read. None when it can be
/// examined (it exists).
pub fn missing_reason(path: &Path) -> Option<String> {
    let err = match std::fs::metadata(path) {
        Ok(_) => return None,
        Err(e) => e,
    };
    // ELOOP: too many levels of symbolic links.
    if err.raw_os_error() == Some(40) {
        return Some("is a symbolic link loop (it resolves to itself)".into());
    }
    if err.kind() == std::io::ErrorKind::NotFound {
        if let Ok(target) = std::fs::read_link(path) {
            return Some(format!(
                "is a dangling symbolic link (its target {} does not exist)",
                target.display()
            ));
        }
        return Some("does not exist".into());
    }
    if err.kind() == std::io::ErrorKind::PermissionDenied {
        return Some("cannot be read (permission denied)".into());
    }
    Some(format!("cannot be read ({err})"))
}

/// Opens `path` as an input file: a one-line error naming the file and why it cannot be read
/// (see [`missing_reason`]; a directory is named as one). Returns the file and its length.
pub fn open_input(path: &Path) -> Result<(File, u64)> {
    if let Some(reason) = missing_reason(path) {
        return Err(Error::Input(format!(
            "cannot open {}: it {reason}",
            path.display()
        )));
    }
    if path.is_dir() {
        return Err(Error::Input(format!(
            "cannot open {}: it is a directory, not a file",
            path.display()
        )));
    }
    let file = File::open(path)
        .map_err(|e| Error::Input(format!("cannot open {}: {e}", path.display())))?;
    let len = file
        .metadata()
        .map_err(|e| Error::Input(format!("cannot open {}: {e}", path.display())))?
        .len();
    Ok((file, len))
}

/// What an `.npy` header declares, checked against the bytes that follow it.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyHeader {
    /// The dtype as numpy writes it (`<f4`, `|b1`, …).
    pub descr: String,
    pub shape: Vec<usize>,
    pub fortran_order: bool,
    /// Bytes of one element.
    pub item_size: u64,
    /// Bytes of the data that the shape claims (equal to the bytes after the header).
    pub data_bytes: u64,
}

impl NpyHeader {
    /// The number of elements.
    pub fn len(&self) -> u64 {
        self.data_bytes / self.item_size.max(1)
    }

    pub fn is_empty(&self) -> bool {
        self.data_bytes == 0
    }
}

/// The shape as numpy prints it: `(3,)`, `(1000000000000, 1)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// numpy's name for a simple dtype descriptor (`<f4` → `float32 ('<f4')`), or the descriptor.
pub fn dtype_name(descr: &str) -> String {
    let order = descr.chars().next().filter(|c| "<>|=".contains(*c));
    let body = if order.is_some() { &descr[1..] } else { descr };
    let (kind, size) = body.split_at(body.len().min(1));
    let bits = size.parse::<u32>().ok().map(|b| b * 8);
    let name = match (kind, bits) {
        ("f", Some(b)) => format!("float{b}"),
        ("i", Some(b)) => format!("int{b}"),
        ("u", Some(b)) => format!("uint{b}"),
        ("c", Some(b)) => format!("complex{b}"),
        ("b", Some(8)) => "bool".into(),
        _ => return format!("'{descr}'"),
    };
    let big = if order == Some('>') {
        "big-endian "
    } else {
        ""
    };
    format!("{big}{name} ('{descr}')")
}

/// Bytes of one element of a simple dtype (`<f4` → 4); None for structured or unknown dtypes.
fn item_size(descr: &str) -> Option<u64> {
    let body = descr.trim_start_matches(['<', '>', '|', '=']);
    let mut chars = body.chars();
    let kind = chars.next()?;
    if !"biufc".contains(kind) {
        return None;
    }
    chars.as_str().parse().ok().filter(|&s: &u64| s > 0)
}

/// Reads and checks an `.npy` header from `r`, whose whole stream is `total` bytes long; `what`
/// names the array in errors. The header's length field, its dictionary and the bytes its shape
/// claims are each checked against `total` before any of them is allocated, and the data against
/// the memory available.
pub fn read_npy_header(r: &mut impl Read, total: u64, what: &str) -> Result<NpyHeader> {
    let bad = |msg: String| Error::Input(format!("{what}: {msg}"));
    let mut prefix = [0u8; 12];
    let got = read_up_to(r, &mut prefix[..8]).map_err(|e| bad(format!("cannot read ({e})")))?;
    const MAGIC: &[u8] = b"\x93NUMPY";
    if got < MAGIC.len() || &prefix[..MAGIC.len()] != MAGIC {
        return Err(bad(format!(
            "not a readable .npy file: it does not start with numpy's magic string \\x93NUMPY ({})",
            if got < MAGIC.len() && prefix[..got] == MAGIC[..got] {
                format!("the file ends after {got} bytes")
            } else {
                "it is some other kind of file".into()
            }
        )));
    }
    if got < 8 {
        return Err(bad(
            "not a readable .npy file: it ends inside its header (truncated)".into(),
        ));
    }
    let len_bytes = match (prefix[6], prefix[7]) {
        (1, 0) => 2,
        (2, 0) | (3, 0) => 4,
        (major, minor) => {
            return Err(bad(format!(
                "not a readable .npy file: format version {major}.{minor} (numpy writes 1.0, 2.0 or 3.0)"
            )));
        }
    };
    let prefix_len = 8 + len_bytes;
    if read_up_to(r, &mut prefix[8..prefix_len]).map_err(|e| bad(format!("cannot read ({e})")))?
        < len_bytes
    {
        return Err(bad(
            "not a readable .npy file: it ends inside its header (truncated)".into(),
        ));
    }
    let header_len = if len_bytes == 2 {
        u64::from(u16::from_le_bytes([prefix[8], prefix[9]]))
    } else {
        u64::from(u32::from_le_bytes([
            prefix[8], prefix[9], prefix[10], prefix[11],
        ]))
    };
    let after_prefix = total.saturating_sub(prefix_len as u64);
    if header_len > after_prefix {
        return Err(bad(format!(
            "not a readable .npy file: its header claims {header_len} bytes, but only {after_prefix} follow (truncated, or a corrupt header)"
        )));
    }
    let mut bytes = vec![0u8; prefix_len + header_len as usize];
    bytes[..prefix_len].copy_from_slice(&prefix[..prefix_len]);
    r.read_exact(&mut bytes[prefix_len..]).map_err(|e| {
        bad(format!(
            "not a readable .npy file: cannot read its {header_len}-byte header ({e})"
        ))
    })?;
    let header = Header::from_reader(&mut bytes.as_slice()).map_err(|e| {
        // The parser's syntax errors draw an ASCII-art pointer over several lines: keep its
        // first line and show the dictionary instead.
        let text = e.to_string();
        let reason = text.split(" --> ").next().unwrap_or(&text);
        let reason = reason.trim().trim_end_matches(':').to_string();
        let dict = String::from_utf8_lossy(&bytes[prefix_len..]);
        let dict: String = one_line(&dict).chars().take(120).collect();
        bad(format!(
            "not a readable .npy file: bad header ({}; the header reads `{dict}`)",
            one_line(&reason)
        ))
    })?;
    let descr = match header.type_descriptor.as_string() {
        Some(s) => s.clone(),
        None => {
            return Err(bad(format!(
                "the array has the structured dtype {}; arrays of plain numbers or bools are read",
                one_line(&header.type_descriptor.to_string())
            )));
        }
    };
    let size = item_size(&descr).ok_or_else(|| {
        bad(format!(
            "dtype '{descr}' is not a plain number or bool type; arrays of plain numbers or bools are read"
        ))
    })?;
    let shape = header.shape.clone();
    let claimed = shape
        .iter()
        .try_fold(size, |acc, &d| acc.checked_mul(d as u64))
        .ok_or_else(|| {
            bad(format!(
                "the header claims shape {} of {}: more bytes than a 64-bit size can count (a corrupt header)",
                shape_str(&shape),
                dtype_name(&descr)
            ))
        })?;
    let have = after_prefix - header_len;
    if claimed > have {
        return Err(bad(format!(
            "the header claims shape {} of {} ({claimed} bytes), but only {have} bytes of data follow it: the file is truncated or its header is wrong",
            shape_str(&shape),
            dtype_name(&descr)
        )));
    }
    if claimed < have {
        return Err(bad(format!(
            "the header claims shape {} of {} ({claimed} bytes), but {have} bytes of data follow it: the header is wrong",
            shape_str(&shape),
            dtype_name(&descr)
        )));
    }
    check_memory(what, claimed)?;
    Ok(NpyHeader {
        descr,
        shape,
        fortran_order: header.layout.is_fortran(),
        item_size: size,
        data_bytes: claimed,
    })
}

/// Reads into `buf` until it is full or the stream ends; returns the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// One line for an error of ndarray-npy's reader, after the header was checked.
fn npy_read_error(what: &str, expected: &str, header: &NpyHeader, e: ReadNpyError) -> Error {
    let detail = match e {
        ReadNpyError::WrongDescriptor(_) => format!(
            "expected dtype {expected}, found {}",
            dtype_name(&header.descr)
        ),
        ReadNpyError::WrongNdim(want, found) => format!(
            "expected a {}-D array, found a {found}-D array of shape {}",
            want.map_or("?".to_string(), |d| d.to_string()),
            shape_str(&header.shape)
        ),
        ReadNpyError::MissingData => "the data ends early (truncated)".into(),
        ReadNpyError::Io(io) => format!(
            "cannot read its data ({}): the file is truncated or corrupt",
            one_line(&io.to_string())
        ),
        other => format!(
            "not a readable .npy array ({})",
            one_line(&other.to_string())
        ),
    };
    Error::Input(format!("{what}: {detail}"))
}

/// Reads a `.npy` file of element type `A` and dimension `D`, with a one-line error naming the file
/// and what is wrong: the dtype (`dtype` names the one expected) or the number of dimensions, or
/// a header that claims more (or less) data than the file holds.
pub fn read_npy<A: ReadableElement, D: Dimension>(path: &Path, dtype: &str) -> Result<Array<A, D>> {
    let (mut file, len) = open_input(path)?;
    let what = path.display().to_string();
    let header = read_npy_header(&mut file, len, &what)?;
    let (file, _) = open_input(path)?;
    Array::<A, D>::read_npy(std::io::BufReader::new(file))
        .map_err(|e| npy_read_error(&what, dtype, &header, e))
}

/// One byte of a bool or uint8 array as stored: a bool byte other than 0 and 1 stays visible, so
/// that the caller can name its row (ndarray-npy refuses such a byte without saying where).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RawByte(pub u8);

impl ReadableElement for RawByte {
    fn read_to_end_exact_vec<R: Read>(
        mut reader: R,
        type_desc: &py_literal::Value,
        len: usize,
    ) -> std::result::Result<Vec<Self>, ndarray_npy::ReadDataError> {
        match type_desc.as_string().map(String::as_str) {
            Some("|b1" | "|u1" | "u1" | "B") => {}
            _ => {
                return Err(ndarray_npy::ReadDataError::WrongDescriptor(
                    type_desc.clone(),
                ));
            }
        }
        let mut bytes = vec![0u8; len];
        reader.read_exact(&mut bytes)?;
        let mut extra = [0u8; 1];
        if reader.read(&mut extra)? != 0 {
            return Err(ndarray_npy::ReadDataError::ExtraBytes(1));
        }
        Ok(bytes.into_iter().map(RawByte).collect())
    }
}

/// A file that, after its first failed write or seek (a full disk), closes and turns into a
/// sink that accepts everything and keeps a consistent position: the error reaches the caller
/// once, and the zip writer's clean-up when it is dropped then succeeds quietly instead of
/// printing "ZipWriter drop failed" on stderr (the caller removes the file anyway).
struct SinkAfterError {
    file: Option<File>,
    pos: u64,
    len: u64,
}

impl SinkAfterError {
    fn advance(&mut self, n: usize) {
        self.pos += n as u64;
        self.len = self.len.max(self.pos);
    }
}

impl std::io::Write for SinkAfterError {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = match &mut self.file {
            Some(f) => f.write(buf).inspect_err(|_| self.file = None)?,
            None => buf.len(),
        };
        self.advance(n);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.file {
            Some(f) => f.flush().inspect_err(|_| self.file = None),
            None => Ok(()),
        }
    }
}

impl std::io::Seek for SinkAfterError {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        if let Some(f) = &mut self.file {
            self.pos = f.seek(to).inspect_err(|_| self.file = None)?;
            self.len = self.len.max(self.pos);
            return Ok(self.pos);
        }
        let target = match to {
            std::io::SeekFrom::Start(p) => Some(p),
            std::io::SeekFrom::End(d) => self.len.checked_add_signed(d),
            std::io::SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        self.pos = target.ok_or_else(|| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
        Ok(self.pos)
    }
}

/// Writes named arrays into an uncompressed `.npz` file. Write it through
/// [`write_file_atomic`] so that a failure leaves no half file behind.
pub struct Npz {
    writer: NpzWriter<SinkAfterError>,
    path: PathBuf,
}

impl Npz {
    pub fn create(path: &Path) -> Result<Self> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).at(parent)?;
        }
        let file = SinkAfterError {
            file: Some(File::create(path).at(path)?),
            pos: 0,
            len: 0,
        };
        Ok(Self {
            writer: NpzWriter::new(file),
            path: path.to_path_buf(),
        })
    }

    pub fn add<A: WritableElement, D: Dimension>(
        &mut self,
        name: &str,
        array: &Array<A, D>,
    ) -> Result<()> {
        self.writer.add_array(name, array).map_err(|e| {
            Error::Input(format!(
                "{}: writing `{name}`: {}",
                self.path.display(),
                one_line(&e.to_string())
            ))
        })
    }

    pub fn finish(self) -> Result<()> {
        let err = |e: String| Error::Input(format!("{}: {}", self.path.display(), one_line(&e)));
        let mut sink = self.writer.finish().map_err(|e| err(e.to_string()))?;
        match sink.file.take() {
            Some(mut f) => std::io::Write::flush(&mut f).map_err(|e| err(e.to_string())),
            None => Err(err("a write failed".into())),
        }
    }
}

/// An `.npz` file open for reading (numpy's `savez`, and `savez_compressed`'s deflated members);
/// `get` names the file and the array in its errors and checks the sizes every member declares
/// before reading it.
pub struct NpzFile {
    zip: ZipArchive<File>,
    path: PathBuf,
    len: u64,
}

/// Opens an `.npz` file.
pub fn read_npz(path: &Path) -> Result<NpzFile> {
    let (file, len) = open_input(path)?;
    let zip = ZipArchive::new(file).map_err(|e| {
        Error::Input(format!(
            "{}: not a readable .npz file ({}): it is truncated, or not an .npz (zip) file",
            path.display(),
            zip_error(&e)
        ))
    })?;
    Ok(NpzFile {
        zip,
        path: path.to_path_buf(),
        len,
    })
}

impl NpzFile {
    /// The names of the arrays in the file (numpy's `name.npy` members, without `.npy`).
    pub fn names(&mut self) -> Result<Vec<String>> {
        Ok(self
            .zip
            .file_names()
            .map(|n| n.strip_suffix(".npy").unwrap_or(n).to_string())
            .collect())
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the file holds array `name`.
    pub fn has(&self, name: &str) -> bool {
        self.index(name).is_some()
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.zip
            .index_for_name(name)
            .or_else(|| self.zip.index_for_name(&format!("{name}.npy")))
    }

    fn what(&self, name: &str) -> String {
        format!("{}: array `{name}`", self.path.display())
    }

    /// The error for an array `name` that the file does not hold, listing those it does.
    pub fn no_array(&mut self, name: &str) -> Error {
        let known = self.names().unwrap_or_default().join(", ");
        Error::Input(format!(
            "{}: no array `{name}` (it holds: {known})",
            self.path.display()
        ))
    }

    fn index_or_error(&mut self, name: &str) -> Result<usize> {
        match self.index(name) {
            Some(i) => Ok(i),
            None => Err(self.no_array(name)),
        }
    }

    /// The header of array `name`, checked: the member's declared length against its stored bytes
    /// (stored: equal; deflated: at most [`MAX_DEFLATE_RATIO`] times), its stored bytes against the
    /// file's length, and the header's shape against the member's length.
    pub fn header(&mut self, name: &str) -> Result<NpyHeader> {
        let index = self.index_or_error(name)?;
        let what = self.what(name);
        let file_len = self.len;
        let bad = |msg: String| Error::Input(format!("{what}: {msg}"));
        let mut entry = self
            .zip
            .by_index(index)
            .map_err(|e| bad(format!("cannot read it ({})", zip_error(&e))))?;
        let (size, stored) = (entry.size(), entry.compressed_size());
        match entry.compression() {
            CompressionMethod::Stored if size != stored => {
                return Err(bad(format!(
                    "the archive claims {size} bytes for it but stores {stored}: the file is corrupt"
                )));
            }
            CompressionMethod::Stored => {}
            CompressionMethod::Deflated => {
                let limit = stored
                    .saturating_mul(MAX_DEFLATE_RATIO)
                    .saturating_add(DEFLATE_SLACK);
                if size > limit {
                    return Err(bad(format!(
                        "the archive claims it inflates from {stored} to {size} bytes, more than deflate can ({MAX_DEFLATE_RATIO}:1): the file is corrupt"
                    )));
                }
            }
            other => {
                return Err(bad(format!(
                    "it is compressed with {other:?}; this tool reads numpy's savez (stored) and savez_compressed (deflate) members"
                )));
            }
        }
        if entry.data_start().saturating_add(stored) > file_len {
            return Err(bad(format!(
                "the archive places its {stored} stored bytes past the end of the {file_len}-byte file: the file is truncated"
            )));
        }
        read_npy_header(&mut entry, size, &what)
    }

    /// Reads array `name` (numpy writes it as `name.npy` inside the archive) after checking its
    /// header ([`NpzFile::header`]).
    pub fn get<A: ReadableElement, D: Dimension>(&mut self, name: &str) -> Result<Array<A, D>> {
        let header = self.header(name)?;
        let index = self.index_or_error(name)?;
        let what = self.what(name);
        let entry = self
            .zip
            .by_index(index)
            .map_err(|e| Error::Input(format!("{what}: cannot read it ({})", zip_error(&e))))?;
        Array::<A, D>::read_npy(entry).map_err(|e| {
            let e = match e {
                ReadNpyError::WrongDescriptor(_) => {
                    return Error::Input(format!(
                        "{what} has the wrong dtype ({})",
                        dtype_name(&header.descr)
                    ));
                }
                ReadNpyError::WrongNdim(_, found) => {
                    return Error::Input(format!(
                        "{what} has the wrong number of dimensions ({found}; shape {})",
                        shape_str(&header.shape)
                    ));
                }
                other => other,
            };
            npy_read_error(&what, &header.descr, &header, e)
        })
    }
}

/// A hidden name beside `path`: `.<name>.<suffix>` (a stale one from an interrupted write is
/// replaced by the next write; one writer per destination at a time).
fn beside(path: &Path, suffix: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    path.with_file_name(format!(".{name}.{suffix}"))
}

/// Flushes a file or directory to disk (a directory: the names in it).
fn sync_path(path: &Path) -> Result<()> {
    File::open(path).and_then(|f| f.sync_all()).at(path)
}

/// Flushes every file and directory under `dir`, and `dir` itself.
fn sync_tree(dir: &Path) -> Result<()> {
    for entry in std::fs::read_dir(dir).at(dir)? {
        let entry = entry.at(dir)?;
        let path = entry.path();
        let kind = entry.file_type().at(&path)?;
        if kind.is_dir() {
            sync_tree(&path)?;
        } else if kind.is_file() {
            sync_path(&path)?;
        }
    }
    sync_path(dir)
}

/// The directory a path lives in (`.` for a bare name).
fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Writes the file `path` without ever leaving half of it: `write` writes a temporary file beside
/// it (`.<name>.tmp`: the same directory, so the same file system), which is flushed to disk and
/// then renamed over `path`. An error (a full disk included) or an interruption leaves the old file, or none; the
/// temporary file is removed on error. Missing parent directories are created.
pub fn write_file_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = parent_dir(path);
    std::fs::create_dir_all(&dir).at(&dir)?;
    let tmp = beside(path, "tmp");
    let result = write(&tmp)
        .and_then(|()| sync_path(&tmp))
        .and_then(|()| std::fs::rename(&tmp, path).at(path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(not_written(path, e));
    }
    sync_path(&dir)
}

/// A failed write of `dest`, saying that nothing there changed.
fn not_written(dest: &Path, e: Error) -> Error {
    Error::Input(format!(
        "{} was not written (an existing one is unchanged): {}",
        dest.display(),
        one_line(&e.to_string())
    ))
}

/// Writes the directory `dest` without ever leaving half of it: `save` fills a temporary
/// directory beside it (`.<name>.tmp`), whose files are flushed to disk; then it takes
/// `dest`'s place in one step — on Linux an atomic exchange with the old directory (`renameat2`
/// with `RENAME_EXCHANGE`), which is removed afterwards; elsewhere, or on a file system without
/// the exchange, the old directory is first renamed aside (`.<name>.old`). An error (a full
/// disk included) leaves `dest` as it was and removes the temporary directory.
pub fn write_dir_atomic(dest: &Path, save: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = parent_dir(dest);
    std::fs::create_dir_all(&dir).at(&dir)?;
    let tmp = beside(dest, "tmp");
    if std::fs::symlink_metadata(&tmp).is_ok() {
        std::fs::remove_dir_all(&tmp).at(&tmp)?;
    }
    std::fs::create_dir(&tmp).at(&tmp)?;
    let result = save(&tmp)
        .and_then(|()| sync_tree(&tmp))
        .and_then(|()| replace_dir(&tmp, dest));
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(not_written(dest, e));
    }
    sync_path(&dir)
}

/// Puts the complete directory `new` in `dest`'s place (see [`write_dir_atomic`]).
fn replace_dir(new: &Path, dest: &Path) -> Result<()> {
    if std::fs::symlink_metadata(dest).is_err() {
        return std::fs::rename(new, dest).at(dest);
    }
    if exchange(new, dest).is_ok() {
        // `new` now names the old directory.
        return std::fs::remove_dir_all(new).at(new);
    }
    let old = beside(dest, "old");
    if std::fs::symlink_metadata(&old).is_ok() {
        std::fs::remove_dir_all(&old).at(&old)?;
    }
    std::fs::rename(dest, &old).at(&old)?;
    if let Err(e) = std::fs::rename(new, dest) {
        let _ = std::fs::rename(&old, dest);
        return Err(Error::Io {
            path: dest.to_path_buf(),
            source: e,
        });
    }
    std::fs::remove_dir_all(&old).at(&old)
}

/// Swaps two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        CString::new(p.as_os_str().as_bytes())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))
    };
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths; renameat2 only reads them.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// Reads a JSON part of a checkpoint (what a learner's `save` wrote).
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).at(path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::Input(format!("{}: corrupt checkpoint file ({e})", path.display())))
}

/// Writes a JSON part of a checkpoint.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string(value).expect("checkpoint state serialises");
    std::fs::write(path, text).at(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `.npy` of `data_bytes` bytes whose header claims `shape` of float32.
    fn npy_claiming(shape: &str, data_bytes: usize) -> Vec<u8> {
        let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        let mut header = dict.into_bytes();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(b' ');
        }
        header.push(b'\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(&header);
        out.extend(std::iter::repeat_n(0u8, data_bytes));
        out
    }

    fn header_of(bytes: &[u8]) -> Result<NpyHeader> {
        read_npy_header(&mut &bytes[..], bytes.len() as u64, "x.npy")
    }

    #[test]
    fn a_header_is_checked_against_the_bytes_that_follow_it() {
        let ok = header_of(&npy_claiming("(3, 2)", 24)).unwrap();
        assert_eq!(
            (ok.shape.clone(), ok.item_size, ok.len()),
            (vec![3, 2], 4, 6)
        );
        // The file: 169 bytes claiming (10^12, 1).
        let huge = npy_claiming("(1000000000000, 1)", 41);
        assert_eq!(huge.len(), 169);
        let e = header_of(&huge).unwrap_err().to_string();
        assert!(
            e.contains("claims shape (1000000000000, 1) of float32 ('<f4') (4000000000000 bytes)")
                && e.contains("only 41 bytes"),
            "{e}"
        );
        let e = header_of(&npy_claiming("(3, 2)", 25))
            .unwrap_err()
            .to_string();
        assert!(e.contains("(24 bytes), but 25 bytes of data follow"), "{e}");
        // A product that overflows 64 bits.
        let e = header_of(&npy_claiming("(18446744073709551615, 4)", 0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("more bytes than a 64-bit size"), "{e}");
        // A length field larger than the file.
        let mut long = npy_claiming("(3,)", 12);
        long[8..10].copy_from_slice(&60000u16.to_le_bytes());
        let e = header_of(&long).unwrap_err().to_string();
        assert!(e.contains("header claims 60000 bytes"), "{e}");
        // Every error is one line.
        let mut garbled = npy_claiming("(3,)", 12);
        garbled[20] = b'!';
        let e = header_of(&garbled).unwrap_err().to_string();
        assert!(!e.contains('\n') && e.contains("bad header"), "{e}");
    }

    #[test]
    fn memory_is_checked_before_allocating() {
        if let Some(avail) = available_memory() {
            let e = check_memory("x.npz: array `a`", avail.saturating_mul(2))
                .unwrap_err()
                .to_string();
            assert!(e.contains("x.npz: array `a`: reading it needs"), "{e}");
        }
        assert!(check_memory("small", 1024).is_ok());
    }

    #[test]
    fn names_for_dtypes_and_shapes() {
        assert_eq!(dtype_name("<f4"), "float32 ('<f4')");
        assert_eq!(dtype_name("|b1"), "bool ('|b1')");
        assert_eq!(dtype_name(">i8"), "big-endian int64 ('>i8')");
        assert_eq!(shape_str(&[3]), "(3,)");
        assert_eq!(shape_str(&[]), "()");
        assert_eq!(human_bytes(4_000_000_000_000), "4.0 TB");
    }

    #[test]
    fn atomic_writes_leave_the_old_file_or_directory_on_error() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("out.npz");
        std::fs::write(&file, b"good").unwrap();
        let e = write_file_atomic(&file, |tmp| {
            std::fs::write(tmp, b"half").unwrap();
            Err(Error::Input("disk full".into()))
        });
        assert!(e.is_err());
        assert_eq!(std::fs::read(&file).unwrap(), b"good");
        write_file_atomic(&file, |tmp| std::fs::write(tmp, b"new").at(tmp)).unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"new");

        let model = dir.path().join("model");
        std::fs::create_dir(&model).unwrap();
        std::fs::write(model.join("model.json"), b"old").unwrap();
        std::fs::write(model.join("weights"), b"old").unwrap();
        let e = write_dir_atomic(&model, |tmp| {
            std::fs::write(tmp.join("weights"), b"new").unwrap();
            Err(Error::Input("disk full".into()))
        });
        assert!(e.is_err());
        assert_eq!(std::fs::read(model.join("weights")).unwrap(), b"old");
        write_dir_atomic(&model, |tmp| {
            std::fs::write(tmp.join("weights"), b"new").at(tmp)
        })
        .unwrap();
        assert_eq!(std::fs::read(model.join("weights")).unwrap(), b"new");
        assert!(
            !model.join("model.json").exists(),
            "the old directory is replaced whole"
        );
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["model", "out.npz"], "no temporary left behind");
    }

    #[cfg(unix)]
    #[test]
    fn missing_inputs_say_what_they_are() {
        let dir = tempfile::tempdir().unwrap();
        let lp = dir.path().join("loop");
        std::os::unix::fs::symlink(&lp, &lp).unwrap();
        assert!(missing_reason(&lp).unwrap().contains("symbolic link loop"));
        let dangling = dir.path().join("dangling");
        std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
        assert!(
            missing_reason(&dangling)
                .unwrap()
                .contains("dangling symbolic link")
        );
        assert_eq!(
            missing_reason(&dir.path().join("none")).as_deref(),
            Some("does not exist")
        );
        assert!(missing_reason(dir.path()).is_none());
    }
}
