//! Model files: an exported graph's bytes, checked before ONNX Runtime is given them.
//!
//! Every graph `slipmpc export` and `slipmpc quantize` write carries, in its
//! `metadata_props`, a **stamp**: the key [`STAMP_KEY`] with the SHA-256 (64 hex digits) of
//! the file as it would be serialised without that entry. The loader recomputes it from the
//! file alone (no torch, no `onnx` package): a protobuf is a sequence of field records, so the
//! file minus the stamp's record is exactly the serialisation of the model without it, and the
//! stamp is hashed over those bytes. Nothing is circular, and the stamp covers everything else
//! in the file: the graph, every initializer, the opset, the other metadata (threshold, kind,
//! horizon). [`stamped`] writes the stamp as the file's last record (protobuf parsers take
//! fields in any order), so a file cut short anywhere loses or breaks it.
//!
//! Why not the weights' model id (`slipmpc_model_id`)? It hashes the torch state dict, which
//! cannot be recomputed from a graph; it says which export graphs belong to, not whether their
//! bytes are intact.
//!
//! Before ONNX Runtime loads the bytes (the same bytes that were checked: loaded from memory,
//! not read again from the path), [`ModelFile::verify`] also checks that the graph is of the
//! kind it is loaded as (`slipmpc_kind`), of the precision that kind has (`precision`), for
//! the controller's horizon (`horizon`) and context (`context`), that every initializer is
//! finite, and that no tensor lives outside the file (external data would escape the stamp).
//!
//! The reader knows only the wire format and the few ONNX fields it needs (field numbers from
//! `onnx.proto`); it copies nothing and allocates only the metadata strings.

use std::io::Read;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::contract::{CONTEXT, GraphKind, Precision};
use crate::error::{Result, SlipMpcError};

/// Metadata key of the stamp: SHA-256 of the file without this entry.
pub const STAMP_KEY: &str = "slipmpc_sha256";
/// Metadata key of the graph's kind ([`GraphKind::name`]).
pub const KIND_KEY: &str = "slipmpc_kind";
/// Metadata key of the weights' precision ([`Precision::name`]; absent means fp32).
pub const PRECISION_KEY: &str = "precision";
/// Metadata key of the horizon the forward model was trained for.
pub const HORIZON_KEY: &str = "horizon";
/// Metadata key of the context (frames) the forward model reads.
pub const CONTEXT_KEY: &str = "context";
/// Largest model file: protobuf's 2 GiB message limit (ONNX Runtime refuses larger ones too).
pub const MAX_MODEL_BYTES: u64 = (1 << 31) - 1;

// Field numbers of onnx.proto (ONNX IR version 10).
const MODEL_GRAPH: u32 = 7;
const MODEL_METADATA: u32 = 14;
const MODEL_FUNCTIONS: u32 = 25;
const ENTRY_KEY: u32 = 1;
const ENTRY_VALUE: u32 = 2;
const GRAPH_NODE: u32 = 1;
const GRAPH_INITIALIZER: u32 = 5;
const GRAPH_SPARSE_INITIALIZER: u32 = 15;
const SPARSE_VALUES: u32 = 1;
const SPARSE_INDICES: u32 = 2;
const NODE_ATTRIBUTE: u32 = 5;
const FUNCTION_NODE: u32 = 7;
const ATTRIBUTE_TENSOR: u32 = 5;
const ATTRIBUTE_GRAPH: u32 = 6;
const ATTRIBUTE_TENSORS: u32 = 10;
const ATTRIBUTE_GRAPHS: u32 = 11;
const ATTRIBUTE_SPARSE_TENSOR: u32 = 22;
const ATTRIBUTE_SPARSE_TENSORS: u32 = 23;
const TENSOR_DATA_TYPE: u32 = 2;
const TENSOR_FLOAT_DATA: u32 = 4;
const TENSOR_INT32_DATA: u32 = 5;
const TENSOR_NAME: u32 = 8;
const TENSOR_RAW_DATA: u32 = 9;
const TENSOR_DOUBLE_DATA: u32 = 10;
const TENSOR_EXTERNAL_DATA: u32 = 13;
const TENSOR_DATA_LOCATION: u32 = 14;
// TensorProto.DataType values of the floating-point types that can hold NaN or infinity.
const FLOAT: u64 = 1;
const FLOAT16: u64 = 10;
const DOUBLE: u64 = 11;
const BFLOAT16: u64 = 16;
/// Graphs nested in attributes (If, Loop, Scan) deeper than this are refused: slipmpc's have
/// none, and a crafted file must not exhaust the stack.
const MAX_NESTING: usize = 16;

// ---------------------------------------------------------------------------------------------
// Wire format

/// A malformed protobuf: what was wrong, at which byte of the file.
#[derive(Debug)]
struct Malformed {
    what: &'static str,
    offset: usize,
}

type Parsed<T> = std::result::Result<T, Malformed>;

#[derive(Debug, Clone, Copy)]
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

/// One field record: its number, value, and where the record (key included) lies in the file.
#[derive(Debug, Clone, Copy)]
struct Field<'a> {
    number: u32,
    wire: Wire<'a>,
    start: usize,
    end: usize,
    /// File offset of the value's first byte (for nested messages).
    value_at: usize,
}

/// The field records of one message; `base` is the message's offset in the file.
struct Fields<'a> {
    buf: &'a [u8],
    pos: usize,
    base: usize,
}

impl<'a> Fields<'a> {
    fn new(buf: &'a [u8], base: usize) -> Self {
        Self { buf, pos: 0, base }
    }

    fn malformed(&self, what: &'static str) -> Malformed {
        Malformed {
            what,
            offset: self.base + self.pos,
        }
    }

    fn varint(&mut self) -> Parsed<u64> {
        let mut value = 0_u64;
        for shift in (0..64).step_by(7) {
            let Some(&byte) = self.buf.get(self.pos) else {
                return Err(self.malformed("a varint runs past the end"));
            };
            self.pos += 1;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(self.malformed("a varint longer than 10 bytes"))
    }

    fn take(&mut self, len: usize) -> Parsed<&'a [u8]> {
        let end = self
            .pos
            .checked_add(len)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| self.malformed("a field runs past the end (truncated?)"))?;
        let out = &self.buf[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn field(&mut self) -> Parsed<Field<'a>> {
        let start = self.pos;
        let key = self.varint()?;
        let number = u32::try_from(key >> 3)
            .ok()
            .filter(|&n| n >= 1)
            .ok_or_else(|| self.malformed("a field number out of range"))?;
        let value_at = self.base + self.pos;
        let wire = match key & 7 {
            0 => Wire::Varint(self.varint()?),
            1 => {
                let b = self.take(8)?;
                Wire::Fixed64(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
            }
            2 => {
                let len = usize::try_from(self.varint()?)
                    .map_err(|_| self.malformed("a length out of range"))?;
                let at = self.base + self.pos;
                let bytes = self.take(len)?;
                return Ok(Field {
                    number,
                    wire: Wire::Bytes(bytes),
                    start: self.base + start,
                    end: self.base + self.pos,
                    value_at: at,
                });
            }
            5 => {
                let b = self.take(4)?;
                Wire::Fixed32(u32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
            }
            // Groups (3, 4) are not in proto3, which ONNX is; 6 and 7 do not exist.
            _ => return Err(self.malformed("an unknown wire type")),
        };
        Ok(Field {
            number,
            wire,
            start: self.base + start,
            end: self.base + self.pos,
            value_at,
        })
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = Parsed<Field<'a>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.pos >= self.buf.len() {
            return None;
        }
        let field = self.field();
        if field.is_err() {
            self.pos = self.buf.len(); // stop after the first error
        }
        Some(field)
    }
}

impl<'a> Field<'a> {
    /// The value of a length-delimited field, as a nested message's records.
    fn message(&self) -> Parsed<Fields<'a>> {
        match self.wire {
            Wire::Bytes(b) => Ok(Fields::new(b, self.value_at)),
            _ => Err(Malformed {
                what: "a message field with a scalar wire type",
                offset: self.start,
            }),
        }
    }

    fn bytes(&self) -> Parsed<&'a [u8]> {
        match self.wire {
            Wire::Bytes(b) => Ok(b),
            _ => Err(Malformed {
                what: "a bytes field with a scalar wire type",
                offset: self.start,
            }),
        }
    }

    fn text(&self) -> Parsed<&'a str> {
        std::str::from_utf8(self.bytes()?).map_err(|_| Malformed {
            what: "a string that is not UTF-8",
            offset: self.value_at,
        })
    }

    fn varint(&self) -> Parsed<u64> {
        match self.wire {
            Wire::Varint(v) => Ok(v),
            _ => Err(Malformed {
                what: "an integer field with a non-varint wire type",
                offset: self.start,
            }),
        }
    }
}

/// Lowercase hex of `bytes`.
fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut out = String::with_capacity(2 * bytes.len());
    for &b in bytes {
        out.push(char::from(DIGITS[usize::from(b >> 4)]));
        out.push(char::from(DIGITS[usize::from(b & 15)]));
    }
    out
}

fn push_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

fn push_bytes_field(out: &mut Vec<u8>, number: u32, bytes: &[u8]) {
    push_varint(out, u64::from(number) << 3 | 2);
    push_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

// ---------------------------------------------------------------------------------------------
// Tensors

/// What is wrong with a tensor of the graph, if anything.
enum TensorFault {
    External(String),
    NonFinite {
        name: String,
        index: usize,
        value: String,
    },
}

/// Checks one TensorProto: stored in the file, and (for initializers, `finite`) finite.
fn check_tensor(fields: Fields<'_>, finite: bool) -> Parsed<Option<TensorFault>> {
    let mut name = String::new();
    let mut data_type = 0;
    let mut external = false;
    let mut raw: Option<(&[u8], usize)> = None;
    let mut typed: Vec<Field<'_>> = Vec::new();
    for field in fields {
        let field = field?;
        match field.number {
            TENSOR_NAME => field.text()?.clone_into(&mut name),
            TENSOR_DATA_TYPE => data_type = field.varint()?,
            TENSOR_DATA_LOCATION => external |= field.varint()? == 1,
            TENSOR_EXTERNAL_DATA => external = true,
            TENSOR_RAW_DATA => raw = Some((field.bytes()?, field.value_at)),
            TENSOR_FLOAT_DATA | TENSOR_DOUBLE_DATA | TENSOR_INT32_DATA => typed.push(field),
            _ => {}
        }
    }
    if external {
        return Ok(Some(TensorFault::External(name)));
    }
    if !finite {
        return Ok(None);
    }
    let fault = |index: usize, value: String| {
        Some(TensorFault::NonFinite {
            name: name.clone(),
            index,
            value,
        })
    };
    if let Some((bytes, at)) = raw {
        let size = match data_type {
            FLOAT => 4,
            DOUBLE => 8,
            FLOAT16 | BFLOAT16 => 2,
            _ => return Ok(None),
        };
        if !bytes.len().is_multiple_of(size) {
            return Err(Malformed {
                what: "raw tensor data whose length is not a whole number of elements",
                offset: at,
            });
        }
        for (index, b) in bytes.chunks_exact(size).enumerate() {
            if let Some(value) = non_finite(data_type, b) {
                return Ok(fault(index, value));
            }
        }
        return Ok(None);
    }
    // Values in the typed fields: float_data (f32), double_data (f64), int32_data (f16 and
    // bf16 bit patterns), packed or not.
    let mut index = 0;
    for field in typed {
        let relevant = matches!(
            (field.number, data_type),
            (TENSOR_FLOAT_DATA, FLOAT)
                | (TENSOR_DOUBLE_DATA, DOUBLE)
                | (TENSOR_INT32_DATA, FLOAT16 | BFLOAT16)
        );
        if !relevant {
            continue;
        }
        for v in typed_values(&field)? {
            if let Some(value) = non_finite(data_type, &v) {
                return Ok(fault(index, value));
            }
            index += 1;
        }
    }
    Ok(None)
}

/// The little-endian elements of one typed field of a tensor (`float_data` 4 bytes each,
/// `double_data` 8, `int32_data` the 2 of an f16 or bf16 bit pattern), packed or not.
fn typed_values(field: &Field<'_>) -> Parsed<Vec<Vec<u8>>> {
    let mut values: Vec<Vec<u8>> = Vec::new();
    // Each typed field has one scalar wire type (float_data fixed32, double_data fixed64,
    // int32_data varint); another one would be read at the wrong width.
    match (field.number, field.wire) {
        (TENSOR_FLOAT_DATA, Wire::Fixed32(v)) => values.push(v.to_le_bytes().to_vec()),
        (TENSOR_DOUBLE_DATA, Wire::Fixed64(v)) => values.push(v.to_le_bytes().to_vec()),
        (TENSOR_INT32_DATA, Wire::Varint(v)) => {
            values.push((v as u16).to_le_bytes().to_vec());
        }
        (_, Wire::Fixed32(_) | Wire::Fixed64(_) | Wire::Varint(_)) => {
            return Err(Malformed {
                what: "a tensor value of the wrong wire type for its field",
                offset: field.value_at,
            });
        }
        (TENSOR_INT32_DATA, Wire::Bytes(b)) => {
            let mut packed = Fields::new(b, field.value_at);
            while packed.pos < b.len() {
                values.push((packed.varint()? as u16).to_le_bytes().to_vec());
            }
        }
        (_, Wire::Bytes(b)) => {
            let size = if field.number == TENSOR_FLOAT_DATA {
                4
            } else {
                8
            };
            if !b.len().is_multiple_of(size) {
                return Err(Malformed {
                    what: "packed tensor data whose length is not a whole number of elements",
                    offset: field.value_at,
                });
            }
            values.extend(b.chunks_exact(size).map(<[u8]>::to_vec));
        }
    }
    Ok(values)
}

/// The value as text if the little-endian element `b` of `data_type` is NaN or infinite.
fn non_finite(data_type: u64, b: &[u8]) -> Option<String> {
    let half = |exponent: u16, mantissa: u16| {
        let bits = u16::from_le_bytes([b[0], b[1]]);
        (bits & exponent == exponent).then(|| {
            if bits & mantissa != 0 {
                "NaN".to_owned()
            } else if bits & 0x8000 != 0 {
                "-inf".to_owned()
            } else {
                "inf".to_owned()
            }
        })
    };
    match data_type {
        FLOAT => {
            let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            (!v.is_finite()).then(|| format!("{v:?}"))
        }
        DOUBLE => {
            let v = f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8]));
            (!v.is_finite()).then(|| format!("{v:?}"))
        }
        FLOAT16 => half(0x7c00, 0x03ff),
        BFLOAT16 => half(0x7f80, 0x007f),
        _ => None,
    }
}

/// Walks a GraphProto: initializers (finite, in the file), tensors in node attributes (in the
/// file; a Constant may hold ±inf on purpose, e.g. a mask) and nested graphs.
fn check_graph(fields: Fields<'_>, depth: usize) -> Parsed<Option<TensorFault>> {
    if depth > MAX_NESTING {
        return Err(Malformed {
            what: "graphs nested more than 16 deep",
            offset: fields.base,
        });
    }
    for field in fields {
        let field = field?;
        let fault = match field.number {
            GRAPH_INITIALIZER => check_tensor(field.message()?, true)?,
            GRAPH_SPARSE_INITIALIZER => check_sparse(field.message()?, true)?,
            GRAPH_NODE => check_node(field.message()?, depth)?,
            _ => None,
        };
        if fault.is_some() {
            return Ok(fault);
        }
    }
    Ok(None)
}

fn check_sparse(fields: Fields<'_>, finite: bool) -> Parsed<Option<TensorFault>> {
    for field in fields {
        let field = field?;
        let fault = match field.number {
            SPARSE_VALUES => check_tensor(field.message()?, finite)?,
            SPARSE_INDICES => check_tensor(field.message()?, false)?,
            _ => None,
        };
        if fault.is_some() {
            return Ok(fault);
        }
    }
    Ok(None)
}

fn check_node(fields: Fields<'_>, depth: usize) -> Parsed<Option<TensorFault>> {
    for field in fields {
        let field = field?;
        if field.number != NODE_ATTRIBUTE {
            continue;
        }
        for attribute in field.message()? {
            let attribute = attribute?;
            let fault = match attribute.number {
                ATTRIBUTE_TENSOR | ATTRIBUTE_TENSORS => check_tensor(attribute.message()?, false)?,
                ATTRIBUTE_SPARSE_TENSOR | ATTRIBUTE_SPARSE_TENSORS => {
                    check_sparse(attribute.message()?, false)?
                }
                ATTRIBUTE_GRAPH | ATTRIBUTE_GRAPHS => check_graph(attribute.message()?, depth + 1)?,
                _ => None,
            };
            if fault.is_some() {
                return Ok(fault);
            }
        }
    }
    Ok(None)
}

/// Walks a FunctionProto's nodes.
fn check_function(fields: Fields<'_>) -> Parsed<Option<TensorFault>> {
    for field in fields {
        let field = field?;
        if field.number == FUNCTION_NODE {
            let fault = check_node(field.message()?, 0)?;
            if fault.is_some() {
                return Ok(fault);
            }
        }
    }
    Ok(None)
}

// ---------------------------------------------------------------------------------------------
// Model files

/// A model file's bytes with the parts the checks need located.
#[derive(Debug, Clone)]
pub struct ModelFile {
    name: String,
    bytes: Vec<u8>,
    metadata: Vec<(String, String)>,
    /// Record spans `[start, end)` of the stamp entries, and their values.
    stamps: Vec<(usize, usize, String)>,
    /// Where the GraphProto's value lies.
    graph: (usize, usize),
    /// Where each FunctionProto's value lies.
    functions: Vec<(usize, usize)>,
}

impl ModelFile {
    /// Reads and parses `path` (a regular file of at most [`MAX_MODEL_BYTES`]).
    pub fn read(path: &Path) -> Result<Self> {
        let name = path.display().to_string();
        let error = |reason: String| SlipMpcError::Model {
            path: name.clone(),
            reason,
        };
        let meta = match std::fs::metadata(path) {
            Ok(meta) => meta,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                // A dangling symlink says where it points.
                return Err(error(match std::fs::read_link(path) {
                    Ok(target) => {
                        format!("is a symlink to {}, which does not exist", target.display())
                    }
                    Err(_) => "does not exist; expected an ONNX file written by `slipmpc \
                               export` (or slipmpc.models.export_random for untrained ones)"
                        .to_owned(),
                }));
            }
            Err(e) => return Err(error(format!("cannot be read: {e}"))),
        };
        if meta.is_dir() {
            return Err(error(
                "is a directory, expected an ONNX file written by `slipmpc export`".to_owned(),
            ));
        }
        if !meta.is_file() {
            // A FIFO or /dev/zero would block or never end.
            return Err(error(
                "is not a regular file (a device, FIFO or socket), expected an ONNX file"
                    .to_owned(),
            ));
        }
        if meta.len() > MAX_MODEL_BYTES {
            return Err(error(format!(
                "is {} bytes, more than a protobuf can hold (2 GiB)",
                meta.len()
            )));
        }
        let mut bytes = Vec::with_capacity(meta.len() as usize);
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_MODEL_BYTES + 1).read_to_end(&mut bytes))
            .map_err(|e| error(format!("cannot be read: {e}")))?;
        Self::parse(&name, bytes)
    }

    /// Parses `bytes` of an ONNX model; `name` is the file for messages.
    pub fn parse(name: &str, bytes: Vec<u8>) -> Result<Self> {
        let error = |reason: String| SlipMpcError::Model {
            path: name.to_owned(),
            reason,
        };
        if bytes.is_empty() {
            return Err(error("is empty, expected an ONNX model".to_owned()));
        }
        if bytes.len() as u64 > MAX_MODEL_BYTES {
            return Err(error(format!(
                "is {} bytes, more than a protobuf can hold (2 GiB)",
                bytes.len()
            )));
        }
        let parsed = Self::locate(&bytes).map_err(|m| {
            error(format!(
                "is not an ONNX model (truncated, or not a protobuf): {} at byte {}",
                m.what, m.offset
            ))
        })?;
        let (metadata, stamps, graph, functions) = parsed;
        let Some(graph) = graph else {
            return Err(error("is not an ONNX model: it holds no graph".to_owned()));
        };
        let mut seen = std::collections::HashSet::new();
        if let Some((key, _)) = metadata.iter().find(|(k, _)| !seen.insert(k.as_str())) {
            return Err(error(format!(
                "metadata key {key:?} appears more than once"
            )));
        }
        Ok(Self {
            name: name.to_owned(),
            bytes,
            metadata,
            stamps,
            graph,
            functions,
        })
    }

    #[allow(clippy::type_complexity)]
    fn locate(
        bytes: &[u8],
    ) -> Parsed<(
        Vec<(String, String)>,
        Vec<(usize, usize, String)>,
        Option<(usize, usize)>,
        Vec<(usize, usize)>,
    )> {
        let mut metadata = Vec::new();
        let mut stamps = Vec::new();
        let mut graph = None;
        let mut functions = Vec::new();
        for field in Fields::new(bytes, 0) {
            let field = field?;
            match field.number {
                MODEL_GRAPH => {
                    if graph.is_some() {
                        // Protobuf would merge two; ONNX never writes that.
                        return Err(Malformed {
                            what: "a second graph",
                            offset: field.start,
                        });
                    }
                    let b = field.bytes()?;
                    graph = Some((field.value_at, field.value_at + b.len()));
                }
                MODEL_FUNCTIONS => {
                    let b = field.bytes()?;
                    functions.push((field.value_at, field.value_at + b.len()));
                }
                MODEL_METADATA => {
                    let (mut key, mut value) = (String::new(), String::new());
                    for entry in field.message()? {
                        let entry = entry?;
                        match entry.number {
                            ENTRY_KEY => entry.text()?.clone_into(&mut key),
                            ENTRY_VALUE => entry.text()?.clone_into(&mut value),
                            _ => {}
                        }
                    }
                    if key == STAMP_KEY {
                        stamps.push((field.start, field.end, value));
                    } else {
                        metadata.push((key, value));
                    }
                }
                _ => {}
            }
        }
        Ok((metadata, stamps, graph, functions))
    }

    /// The file, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The file's bytes (what ONNX Runtime is to load).
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The file's bytes, taken.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }

    /// The `metadata_props` entries other than the stamp, in file order.
    pub fn metadata(&self) -> &[(String, String)] {
        &self.metadata
    }

    /// The value of metadata `key` (not the stamp's).
    pub fn get(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The stamp's value, if the file carries exactly one.
    pub fn stamp(&self) -> Option<&str> {
        match self.stamps.as_slice() {
            [(_, _, value)] => Some(value),
            _ => None,
        }
    }

    /// SHA-256 (hex) of the file without its stamp entries: what the stamp must be.
    pub fn digest(&self) -> String {
        let mut hasher = Sha256::new();
        let mut at = 0;
        for &(start, end, _) in &self.stamps {
            hasher.update(&self.bytes[at..start]);
            at = end;
        }
        hasher.update(&self.bytes[at..]);
        hex(&hasher.finalize())
    }

    fn error(&self, reason: String) -> SlipMpcError {
        SlipMpcError::Model {
            path: self.name.clone(),
            reason,
        }
    }

    /// Fails unless every initializer is finite and every tensor is stored in the file.
    pub fn check_tensors(&self) -> Result<()> {
        let at = |(start, end): (usize, usize)| Fields::new(&self.bytes[start..end], start);
        let mut fault = check_graph(at(self.graph), 0);
        for &function in &self.functions {
            if matches!(fault, Ok(None)) {
                fault = check_function(at(function));
            }
        }
        match fault {
            Ok(None) => Ok(()),
            Ok(Some(TensorFault::External(name))) => Err(self.error(format!(
                "stores tensor {name:?} in an external file; slipmpc's graphs keep every \
                 tensor inside, where the stamp covers it"
            ))),
            Ok(Some(TensorFault::NonFinite { name, index, value })) => Err(self.error(format!(
                "initializer {name:?} holds {value} at flat index {index}: weights must be \
                 finite (did training diverge?)"
            ))),
            Err(m) => Err(self.error(format!(
                "is not an ONNX model (truncated, or not a protobuf): {} at byte {}",
                m.what, m.offset
            ))),
        }
    }

    /// Checks the file before it is loaded as a graph of `kind`: its stamp, kind, precision,
    /// horizon (when `horizon` is given: the controller's) and context, and its tensors.
    pub fn verify(&self, kind: GraphKind, horizon: Option<usize>) -> Result<()> {
        let reexport = "export the models again (`slipmpc export`, then `slipmpc quantize` \
                        for int8)";
        let stamp = match self.stamps.as_slice() {
            [] => {
                return Err(self.error(format!(
                    "carries no {STAMP_KEY} stamp, so its weights cannot be checked: it was \
                     written by an older slipmpc, or the file was cut short; {reexport}"
                )));
            }
            [(_, _, value)] => value,
            more => {
                return Err(self.error(format!(
                    "carries {} {STAMP_KEY} entries, expected one; {reexport}",
                    more.len()
                )));
            }
        };
        if stamp.len() != 64
            || !stamp
                .bytes()
                .all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
        {
            return Err(self.error(format!(
                "metadata {STAMP_KEY} is {stamp:?}, expected 64 lowercase hex digits; {reexport}"
            )));
        }
        let digest = self.digest();
        if *stamp != digest {
            return Err(self.error(format!(
                "its bytes do not match its {STAMP_KEY} stamp (stamped {}…, the file hashes \
                 to {}…): it was changed or corrupted after export; restore it, or {reexport}",
                &stamp[..16],
                &digest[..16]
            )));
        }
        match self.get(KIND_KEY) {
            Some(got) if got == kind.name() => {}
            Some(got) => {
                return Err(self.error(format!(
                    "is a {got:?} graph (metadata {KIND_KEY}), but is loaded as {kind:?}; is \
                     it under another graph's file name?",
                    kind = kind.name()
                )));
            }
            None => {
                return Err(self.error(format!(
                    "has no metadata {KIND_KEY}, expected {:?}; {reexport}",
                    kind.name()
                )));
            }
        }
        let want = kind.precision();
        let precision = self.get(PRECISION_KEY);
        let precision_ok = match want {
            Precision::Int8 => precision == Some("int8"),
            Precision::Fp32 => matches!(precision, None | Some("fp32")),
        };
        if !precision_ok {
            return Err(self.error(format!(
                "metadata {PRECISION_KEY} is {}, but a {} graph is {} (write the int8 graph \
                 with `slipmpc quantize`)",
                precision.map_or_else(|| "absent (fp32)".to_owned(), |p| format!("{p:?}")),
                kind.name(),
                want.name()
            )));
        }
        if let Some(horizon) = horizon
            && let Some(exported) = self.count(HORIZON_KEY)?
            && exported != horizon
        {
            // The setting is what is wrong (the shape check says the same for static dims).
            return Err(SlipMpcError::parameter(
                "horizon",
                format!(
                    "must equal the models' horizon ({exported}: metadata {HORIZON_KEY} of {})",
                    self.name
                ),
                horizon,
            ));
        }
        if let Some(context) = self.count(CONTEXT_KEY)?
            && context != CONTEXT
        {
            return Err(self.error(format!(
                "was exported for a context of {context} frames (metadata {CONTEXT_KEY}), but \
                 slipmpc feeds {CONTEXT}"
            )));
        }
        self.check_tensors()
    }

    /// Metadata `key` as a count, if present.
    fn count(&self, key: &str) -> Result<Option<usize>> {
        self.get(key)
            .map(|value| {
                value.trim().parse::<usize>().map_err(|_| {
                    self.error(format!(
                        "metadata {key} is {value:?}, expected a whole number"
                    ))
                })
            })
            .transpose()
    }

    /// The file's bytes with a fresh stamp (any earlier stamp entries removed, the new one
    /// appended as the last record), after checking that its tensors are finite and inside it.
    pub fn stamped(&self) -> Result<Vec<u8>> {
        self.check_tensors()?;
        let mut out = Vec::with_capacity(self.bytes.len() + 96);
        let mut at = 0;
        for &(start, end, _) in &self.stamps {
            out.extend_from_slice(&self.bytes[at..start]);
            at = end;
        }
        out.extend_from_slice(&self.bytes[at..]);
        let digest = self.digest();
        let mut entry = Vec::with_capacity(96);
        push_bytes_field(&mut entry, ENTRY_KEY, STAMP_KEY.as_bytes());
        push_bytes_field(&mut entry, ENTRY_VALUE, digest.as_bytes());
        push_bytes_field(&mut out, MODEL_METADATA, &entry);
        Ok(out)
    }
}

/// `bytes` (an ONNX model; `name` for messages) with a fresh stamp: see [`ModelFile::stamped`].
pub fn stamped(name: &str, bytes: Vec<u8>) -> Result<Vec<u8>> {
    ModelFile::parse(name, bytes)?.stamped()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(key: &str, value: &str) -> Vec<u8> {
        let mut e = Vec::new();
        push_bytes_field(&mut e, ENTRY_KEY, key.as_bytes());
        push_bytes_field(&mut e, ENTRY_VALUE, value.as_bytes());
        let mut out = Vec::new();
        push_bytes_field(&mut out, MODEL_METADATA, &e);
        out
    }

    fn tensor(name: &str, data_type: u64, raw: &[u8]) -> Vec<u8> {
        let mut t = Vec::new();
        push_varint(&mut t, 1 << 3); // dims
        push_varint(&mut t, (raw.len() / 4) as u64);
        push_varint(&mut t, u64::from(TENSOR_DATA_TYPE) << 3);
        push_varint(&mut t, data_type);
        push_bytes_field(&mut t, TENSOR_NAME, name.as_bytes());
        push_bytes_field(&mut t, TENSOR_RAW_DATA, raw);
        t
    }

    /// A minimal model: ir_version, a graph with one initializer, and metadata.
    fn model(weights: &[f32], meta: &[(&str, &str)]) -> Vec<u8> {
        let raw: Vec<u8> = weights.iter().flat_map(|w| w.to_le_bytes()).collect();
        let mut graph = Vec::new();
        push_bytes_field(&mut graph, GRAPH_INITIALIZER, &tensor("w", FLOAT, &raw));
        let mut out = vec![0x08, 0x0a]; // ir_version = 10
        push_bytes_field(&mut out, MODEL_GRAPH, &graph);
        for (k, v) in meta {
            out.extend(entry(k, v));
        }
        out
    }

    const KIND: (&str, &str) = (KIND_KEY, "actp_rollout_slip");

    fn parse(bytes: Vec<u8>) -> Result<ModelFile> {
        ModelFile::parse("m.onnx", bytes)
    }

    #[test]
    fn sha256_matches_known_vectors() -> Result<()> {
        // The digest of a file without a stamp is the plain SHA-256 of its bytes.
        let f = parse(model(&[1.0], &[]))?;
        let mut hasher = Sha256::new();
        hasher.update(f.bytes());
        let plain = hex(&hasher.finalize());
        assert_eq!(f.digest(), plain);
        let mut hasher = Sha256::new();
        hasher.update(b"abc");
        let abc = hex(&hasher.finalize());
        assert_eq!(
            abc,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        Ok(())
    }

    #[test]
    fn a_stamped_file_verifies_and_any_changed_byte_is_caught() -> Result<()> {
        let bytes = stamped("m.onnx", model(&[1.0, -2.0, 0.5], &[KIND]))?;
        let f = parse(bytes.clone())?;
        assert!(f.stamp().is_some());
        f.verify(GraphKind::ActpRolloutSlip, Some(10))?;
        // Restamping is idempotent: one stamp, same bytes.
        assert_eq!(stamped("m.onnx", bytes.clone())?, bytes);
        // Flip each byte of the weights in turn: every one is caught (by the stamp, or as a
        // file that no longer parses).
        let raw_at = bytes
            .windows(4)
            .position(|w| w == 0.5_f32.to_le_bytes())
            .unwrap_or(0);
        for i in (raw_at - 8)..(raw_at + 4) {
            let mut bad = bytes.clone();
            bad[i] ^= 0x40;
            let verdict = parse(bad).and_then(|f| f.verify(GraphKind::ActpRolloutSlip, None));
            assert!(
                matches!(verdict, Err(SlipMpcError::Model { .. })),
                "byte {i}"
            );
        }
        Ok(())
    }

    #[test]
    fn truncated_files_are_refused_wherever_they_are_cut() -> Result<()> {
        let bytes = stamped("m.onnx", model(&[1.0; 8], &[KIND]))?;
        for len in 0..bytes.len() {
            let verdict = parse(bytes[..len].to_vec())
                .and_then(|f| f.verify(GraphKind::ActpRolloutSlip, None));
            assert!(verdict.is_err(), "cut at {len}");
        }
        Ok(())
    }

    #[test]
    fn unstamped_double_stamped_and_wrong_metadata_are_refused() -> Result<()> {
        let message = |bytes: Vec<u8>, kind: GraphKind, horizon: Option<usize>| {
            parse(bytes)
                .and_then(|f| f.verify(kind, horizon))
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        let rollout = GraphKind::ActpRolloutSlip;
        let plain = model(&[1.0], &[KIND]);
        assert!(message(plain.clone(), rollout, None).contains("carries no slipmpc_sha256"));
        let mut twice = stamped("m", plain.clone())?;
        twice.extend(entry(STAMP_KEY, &"0".repeat(64)));
        assert!(message(twice, rollout, None).contains("carries 2 slipmpc_sha256 entries"));
        let mut forged = plain.clone();
        forged.extend(entry(STAMP_KEY, &"0".repeat(64)));
        assert!(message(forged, rollout, None).contains("do not match its slipmpc_sha256"));
        let mut short = plain.clone();
        short.extend(entry(STAMP_KEY, "abc"));
        assert!(message(short, rollout, None).contains("expected 64 lowercase hex digits"));
        // Kind, precision, horizon, context.
        let int8 = GraphKind::ActpRolloutSlipInt8;
        let fp32_as_int8 = stamped("m", model(&[1.0], &[(KIND_KEY, int8.name())]))?;
        assert!(message(fp32_as_int8, int8, None).contains("metadata precision is absent (fp32)"));
        let ok_int8 = model(&[1.0], &[(KIND_KEY, int8.name()), (PRECISION_KEY, "int8")]);
        assert_eq!(message(stamped("m", ok_int8)?, int8, None), "");
        let under_int8_name = stamped("m", plain.clone())?;
        assert!(message(under_int8_name, int8, None).contains("is a \"actp_rollout_slip\" graph"));
        let no_kind = stamped("m", model(&[1.0], &[]))?;
        assert!(message(no_kind, rollout, None).contains("has no metadata slipmpc_kind"));
        let h8 = stamped("m", model(&[1.0], &[KIND, (HORIZON_KEY, "8")]))?;
        let e = parse(h8.clone()).and_then(|f| f.verify(rollout, Some(10)));
        assert!(
            matches!(&e, Err(SlipMpcError::InvalidParameter { name, .. }) if name == "horizon"),
            "{e:?}"
        );
        assert!(
            message(h8.clone(), rollout, Some(10)).contains("must equal the models' horizon (8")
        );
        assert_eq!(message(h8.clone(), rollout, Some(8)), "");
        assert_eq!(message(h8, rollout, None), "");
        let odd = stamped("m", model(&[1.0], &[KIND, (HORIZON_KEY, "ten")]))?;
        assert!(message(odd, rollout, Some(10)).contains("expected a whole number"));
        let c5 = stamped("m", model(&[1.0], &[KIND, (CONTEXT_KEY, "5")]))?;
        assert!(message(c5, rollout, None).contains("context of 5 frames"));
        let dup = model(&[1.0], &[KIND, KIND]);
        assert!(parse(dup).is_err());
        Ok(())
    }

    #[test]
    fn non_finite_weights_and_external_data_are_refused() {
        let nan = model(&[1.0, f32::NAN, 2.0], &[KIND]);
        let e = stamped("m", nan)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            e.contains("initializer \"w\" holds NaN at flat index 1"),
            "{e}"
        );
        let inf = model(&[f32::NEG_INFINITY], &[KIND]);
        assert!(stamped("m", inf).is_err());
        // A float16 infinity (0x7c00) and a bfloat16 NaN (0x7fc0).
        for (data_type, bits) in [(FLOAT16, 0x7c00_u16), (BFLOAT16, 0x7fc0)] {
            let mut graph = Vec::new();
            let raw = [0_u16, bits]
                .iter()
                .flat_map(|b| b.to_le_bytes())
                .collect::<Vec<_>>();
            push_bytes_field(&mut graph, GRAPH_INITIALIZER, &tensor("h", data_type, &raw));
            let mut m = Vec::new();
            push_bytes_field(&mut m, MODEL_GRAPH, &graph);
            assert!(stamped("m", m).is_err(), "{data_type}");
        }
        // float_data (packed) instead of raw_data.
        let mut t = Vec::new();
        push_varint(&mut t, u64::from(TENSOR_DATA_TYPE) << 3);
        push_varint(&mut t, FLOAT);
        let packed: Vec<u8> = [0.0_f32, f32::INFINITY]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        push_bytes_field(&mut t, TENSOR_FLOAT_DATA, &packed);
        let mut graph = Vec::new();
        push_bytes_field(&mut graph, GRAPH_INITIALIZER, &t);
        let mut m = Vec::new();
        push_bytes_field(&mut m, MODEL_GRAPH, &graph);
        let e = stamped("m", m)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("holds inf at flat index 1"), "{e}");
        // External data.
        let mut t = tensor("w", FLOAT, &[]);
        push_varint(&mut t, u64::from(TENSOR_DATA_LOCATION) << 3);
        push_varint(&mut t, 1);
        let mut graph = Vec::new();
        push_bytes_field(&mut graph, GRAPH_INITIALIZER, &t);
        let mut m = Vec::new();
        push_bytes_field(&mut m, MODEL_GRAPH, &graph);
        let e = stamped("m", m)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("in an external file"), "{e}");
    }

    #[test]
    fn typed_tensor_values_of_the_wrong_wire_type_are_malformed_not_a_panic() {
        // graph → initializer {data_type, value}: a double_data value as fixed32 (4 bytes
        // read as 8) and a float_data value as a varint (2 bytes read as 4).
        for bytes in [
            vec![0x3a, 0x09, 0x2a, 0x07, 0x10, 0x0b, 0x55, 0, 0, 0, 0],
            vec![0x3a, 0x06, 0x2a, 0x04, 0x10, 0x01, 0x20, 0x00],
        ] {
            let e = stamped("m", bytes.clone())
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.contains("wrong wire type"), "{bytes:?}: {e}");
        }
    }

    #[test]
    fn garbage_is_not_a_model() {
        for bytes in [
            b"this is not a protobuf\x00\x01".to_vec(),
            b"".to_vec(),
            vec![0xff; 12],
            vec![0x08, 0x0a],       // no graph
            vec![0x3a, 0x05, 0x00], // graph longer than the file
        ] {
            assert!(
                matches!(parse(bytes.clone()), Err(SlipMpcError::Model { .. })),
                "{bytes:?}"
            );
        }
    }

    #[test]
    fn file_system_faults_are_named() {
        let dir = std::env::temp_dir().join(format!("slipmpc-model-file-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let text = |p: &Path| {
            ModelFile::read(p)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(text(&dir).contains("is a directory"));
        assert!(text(&dir.join("nope.onnx")).contains("does not exist"));
        #[cfg(unix)]
        {
            let link = dir.join("dangling.onnx");
            let _ = std::fs::remove_file(&link);
            let _ = std::os::unix::fs::symlink(dir.join("gone.onnx"), &link);
            assert!(text(&link).contains("is a symlink to"), "{}", text(&link));
            assert!(text(Path::new("/dev/zero")).contains("not a regular file"));
        }
        let empty = dir.join("empty.onnx");
        let _ = std::fs::write(&empty, b"");
        assert!(text(&empty).contains("is empty"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    proptest::proptest! {
        #[test]
        fn any_bytes_parse_or_fail_without_panicking(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..256)) {
            if let Ok(file) = ModelFile::parse("m", bytes) {
                let _ = file.verify(GraphKind::Actp, Some(10));
                let _ = file.stamped();
            }
        }

        #[test]
        fn a_mutated_stamped_model_never_verifies(at in 0_usize..1000, byte in 1_u8..=255) {
            let bytes = stamped("m", model(&[1.0, 2.0, 3.0, 4.0], &[KIND, (HORIZON_KEY, "10")]))
                .map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
            let mut bad = bytes.clone();
            let i = at % bad.len();
            bad[i] ^= byte;
            let verdict = parse(bad).and_then(|f| f.verify(GraphKind::ActpRolloutSlip, Some(10)));
            proptest::prop_assert!(verdict.is_err(), "byte {} ^ {}", i, byte);
        }
    }
}
