//! Per-run tables as Apache Parquet (`instances.parquet`, `--instances parquet`): the
//! columns of the CSV tables, in the same order, typed: `instance`, `cell`, `sample` and a
//! `[sensitivity]` study's `design_replicate` and `design_row` as INT64; `controller`,
//! `design_matrix` and `design_swapped` as UTF-8 strings; every swept and drawn key and
//! every metric as DOUBLE, except the flag `diverged` (BOOLEAN). A metric a run leaves
//! undefined (empty in the CSV) is null, as is `design_swapped` outside the `AB` rows;
//! every other column is `REQUIRED`. Snappy-compressed, one row group per [`GROUP_ROWS`]
//! rows, so that a table's bytes depend only on its rows (not on the run's chunks or
//! shards): a resumed, sharded or merged run writes the same file.
//!
//! Both directions go through the CSV text of a row (`csv::StringRecord`), which is what
//! [`super::rows`] checks and copies: a value is written from its shortest round-trip text
//! and read back to the same text, so a Parquet table holds exactly the CSV's values.

use std::fmt::Write as _;
use std::fs::File;
use std::io::Write;
use std::sync::Arc;

use parquet::basic::{Compression, LogicalType, Repetition, Type as Physical};
use parquet::column::reader::get_typed_column_reader;
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;

use crate::model::metrics::{Kind, METRICS};
use crate::study::Study;

/// Rows per row group (a multiple of every controller count up to 4, so a group ends on
/// an instance; about 6 MB of columns held while one is written or read).
pub const GROUP_ROWS: usize = 1 << 15;

/// A column's type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Col {
    Int,
    Double,
    OptDouble,
    Bool,
    Str,
    OptStr,
}

impl Col {
    fn physical(self) -> Physical {
        match self {
            Col::Int => Physical::INT64,
            Col::Double | Col::OptDouble => Physical::DOUBLE,
            Col::Bool => Physical::BOOLEAN,
            Col::Str | Col::OptStr => Physical::BYTE_ARRAY,
        }
    }
    fn optional(self) -> bool {
        matches!(self, Col::OptDouble | Col::OptStr)
    }
    fn name(self) -> &'static str {
        match self {
            Col::Int => "REQUIRED INT64",
            Col::Double => "REQUIRED DOUBLE",
            Col::OptDouble => "OPTIONAL DOUBLE",
            Col::Bool => "REQUIRED BOOLEAN",
            Col::Str => "REQUIRED BYTE_ARRAY (UTF8)",
            Col::OptStr => "OPTIONAL BYTE_ARRAY (UTF8)",
        }
    }
}

/// The columns of `study`'s per-run tables with their Parquet types, in table order.
pub fn columns(study: &Study) -> Vec<(String, Col)> {
    super::columns::header(study)
        .into_iter()
        .map(|name| {
            let col = match name.as_str() {
                "instance" | "cell" | "sample" | "design_replicate" | "design_row" => Col::Int,
                "controller" | "design_matrix" => Col::Str,
                "design_swapped" => Col::OptStr,
                m => match METRICS.iter().find(|d| d.name == m).map(|d| d.kind) {
                    Some(Kind::Flag) => Col::Bool,
                    Some(Kind::Always) | None => Col::Double,
                    Some(Kind::Bound | Kind::WhenDiverged) => Col::OptDouble,
                },
            };
            (name, col)
        })
        .collect()
}

fn schema(cols: &[(String, Col)]) -> parquet::errors::Result<Type> {
    let fields = cols
        .iter()
        .map(|(name, c)| {
            let rep = if c.optional() {
                Repetition::OPTIONAL
            } else {
                Repetition::REQUIRED
            };
            let logical = matches!(c, Col::Str | Col::OptStr).then_some(LogicalType::String);
            Type::primitive_type_builder(name, c.physical())
                .with_repetition(rep)
                .with_logical_type(logical)
                .build()
                .map(Arc::new)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Type::group_type_builder("mc_study_runs")
        .with_fields(fields)
        .build()
}

fn io_err(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(format!("Parquet: {e}"))
}

/// One column of the row group being written (`def`: a nullable column's definition
/// levels, 1 where the row has a value).
enum Buf {
    Int(Vec<i64>),
    Double(Vec<f64>),
    Bool(Vec<bool>),
    Str(Vec<ByteArray>),
}

/// Writes a per-run Parquet table from the rows' CSV text.
pub struct ParquetWriter<W: Write + Send> {
    w: SerializedFileWriter<W>,
    cols: Vec<(String, Col)>,
    bufs: Vec<Buf>,
    defs: Vec<Vec<i16>>,
    rows: usize,
}

impl<W: Write + Send> ParquetWriter<W> {
    pub fn new(study: &Study, w: W) -> std::io::Result<Self> {
        let cols = columns(study);
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .build();
        let w =
            SerializedFileWriter::new(w, Arc::new(schema(&cols).map_err(io_err)?), props.into())
                .map_err(io_err)?;
        let bufs = cols
            .iter()
            .map(|(_, c)| match c {
                Col::Int => Buf::Int(Vec::new()),
                Col::Double | Col::OptDouble => Buf::Double(Vec::new()),
                Col::Bool => Buf::Bool(Vec::new()),
                Col::Str | Col::OptStr => Buf::Str(Vec::new()),
            })
            .collect();
        let defs = vec![Vec::new(); cols.len()];
        Ok(ParquetWriter {
            w,
            cols,
            bufs,
            defs,
            rows: 0,
        })
    }

    /// Appends one row, given as the CSV table writes it.
    pub fn push(&mut self, rec: &csv::StringRecord) -> std::io::Result<()> {
        if rec.len() != self.cols.len() {
            return Err(io_err(format!(
                "a row of {} fields for {} columns",
                rec.len(),
                self.cols.len()
            )));
        }
        for (k, s) in rec.iter().enumerate() {
            let (name, col) = &self.cols[k];
            let bad = || {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("column {name}: `{s}` is not a {}", col.name()),
                )
            };
            if col.optional() {
                self.defs[k].push(i16::from(!s.is_empty()));
                if s.is_empty() {
                    continue;
                }
            }
            match &mut self.bufs[k] {
                Buf::Int(v) => v.push(s.parse().map_err(|_| bad())?),
                Buf::Double(v) => v.push(s.parse().map_err(|_| bad())?),
                Buf::Bool(v) => v.push(match s {
                    "true" => true,
                    "false" => false,
                    _ => return Err(bad()),
                }),
                Buf::Str(v) => v.push(ByteArray::from(s.as_bytes().to_vec())),
            }
        }
        self.rows += 1;
        if self.rows == GROUP_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the rows held as one row group.
    fn flush(&mut self) -> std::io::Result<()> {
        if self.rows == 0 {
            return Ok(());
        }
        let mut g = self.w.next_row_group().map_err(io_err)?;
        for (k, buf) in self.bufs.iter_mut().enumerate() {
            let mut c = g
                .next_column()
                .map_err(io_err)?
                .ok_or_else(|| io_err("fewer columns than the schema"))?;
            let def = self.cols[k].1.optional().then_some(&self.defs[k][..]);
            match buf {
                Buf::Int(v) => c.typed::<Int64Type>().write_batch(v, def, None),
                Buf::Double(v) => c.typed::<DoubleType>().write_batch(v, def, None),
                Buf::Bool(v) => c.typed::<BoolType>().write_batch(v, def, None),
                Buf::Str(v) => c.typed::<ByteArrayType>().write_batch(v, def, None),
            }
            .map_err(io_err)?;
            c.close().map_err(io_err)?;
            match buf {
                Buf::Int(v) => v.clear(),
                Buf::Double(v) => v.clear(),
                Buf::Bool(v) => v.clear(),
                Buf::Str(v) => v.clear(),
            }
            self.defs[k].clear();
        }
        g.close().map_err(io_err)?;
        self.rows = 0;
        Ok(())
    }

    /// Writes the last row group and the footer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.flush()?;
        self.w.into_inner().map_err(io_err)
    }
}

/// One column of the row group being read, a value per row.
enum Data {
    Int(Vec<i64>),
    Double(Vec<Option<f64>>),
    Bool(Vec<bool>),
    Str(Vec<Option<ByteArray>>),
}

/// Reads a per-run Parquet table row by row, as the CSV text of each row.
pub struct ParquetRows {
    file: SerializedFileReader<File>,
    cols: Vec<(String, Col)>,
    /// The next row group.
    group: usize,
    data: Vec<Data>,
    /// The next row of the group held, and its rows.
    at: usize,
    len: usize,
    /// Rows read so far.
    pub row: u64,
}

thread_local! {
    /// Whether this thread is inside [`guarded`] (its panics are errors, not printed).
    static GUARDED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f`, which reads a Parquet file, so that a panic inside the parquet crate (57.x
/// panics on some corrupt files: an RLE decoder's index, a thrift `unwrap` in the footer)
/// is an error that says the file is damaged, and prints nothing.
fn guarded<T>(f: impl FnOnce() -> Result<T, String>) -> Result<T, String> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !GUARDED.with(|g| g.get()) {
                prev(info);
            }
        }));
    });
    let was = GUARDED.with(|g| g.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(was));
    r.unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        Err(format!(
            "damaged: not a Parquet table mc-study can read (its decoder failed: {why}); run the study again"
        ))
    })
}

impl ParquetRows {
    /// Reads the table in `f`, which must have exactly `study`'s columns and types.
    pub fn new(f: File, study: &Study) -> Result<Self, String> {
        guarded(|| Self::open(f, study))
    }

    fn open(f: File, study: &Study) -> Result<Self, String> {
        let file = SerializedFileReader::new(f)
            .map_err(|e| format!("not a Parquet file that can be read ({e})"))?;
        let cols = columns(study);
        let schema = file.metadata().file_metadata().schema_descr_ptr();
        let got = schema.columns();
        let names = |v: &mut dyn Iterator<Item = String>| v.collect::<Vec<_>>().join(", ");
        if got.len() != cols.len()
            || got
                .iter()
                .zip(&cols)
                .any(|(g, (n, _))| g.path().parts().len() != 1 || g.name() != n)
        {
            return Err(format!(
                "its columns are [{}], but study.toml's tables have [{}]: the table does not match study.toml",
                names(&mut got.iter().map(|g| g.path().string())),
                names(&mut cols.iter().map(|(n, _)| n.clone()))
            ));
        }
        for (g, (n, c)) in got.iter().zip(&cols) {
            let optional = g.max_def_level() > 0;
            if g.physical_type() != c.physical() || optional != c.optional() {
                return Err(format!(
                    "column {n} is {} {}, expected {}: not a table mc-study wrote",
                    if optional { "OPTIONAL" } else { "REQUIRED" },
                    g.physical_type(),
                    c.name()
                ));
            }
        }
        Ok(ParquetRows {
            file,
            cols,
            group: 0,
            data: Vec::new(),
            at: 0,
            len: 0,
            row: 0,
        })
    }

    /// The column names.
    pub fn header(&self) -> csv::StringRecord {
        self.cols.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// Reads the next row group's columns.
    fn load(&mut self) -> Result<(), String> {
        guarded(|| self.load_group())
    }

    fn load_group(&mut self) -> Result<(), String> {
        let g = self.group;
        let rg = self.file.get_row_group(g).map_err(|e| e.to_string())?;
        let n = rg.metadata().num_rows() as usize;
        let mut data = Vec::with_capacity(self.cols.len());
        for (k, (name, col)) in self.cols.iter().enumerate() {
            let err =
                |e: parquet::errors::ParquetError| format!("row group {g}, column {name}: {e}");
            let cr = rg.get_column_reader(k).map_err(err)?;
            let mut def = Vec::new();
            let d = col.optional().then_some(&mut def);
            let read = match col {
                Col::Int => {
                    let mut v = Vec::with_capacity(n);
                    let r =
                        get_typed_column_reader::<Int64Type>(cr).read_records(n, d, None, &mut v);
                    let got = r.map_err(err)?;
                    data.push(Data::Int(v));
                    got
                }
                Col::Bool => {
                    let mut v = Vec::with_capacity(n);
                    let r =
                        get_typed_column_reader::<BoolType>(cr).read_records(n, d, None, &mut v);
                    let got = r.map_err(err)?;
                    data.push(Data::Bool(v));
                    got
                }
                Col::Double | Col::OptDouble => {
                    let mut v = Vec::with_capacity(n);
                    let r =
                        get_typed_column_reader::<DoubleType>(cr).read_records(n, d, None, &mut v);
                    let got = r.map_err(err)?;
                    data.push(Data::Double(spread(v, &def, n)));
                    got
                }
                Col::Str | Col::OptStr => {
                    let mut v = Vec::with_capacity(n);
                    let r = get_typed_column_reader::<ByteArrayType>(cr)
                        .read_records(n, d, None, &mut v);
                    let got = r.map_err(err)?;
                    data.push(Data::Str(spread(v, &def, n)));
                    got
                }
            };
            if read.0 != n {
                return Err(format!(
                    "row group {g}, column {name}: {} of its {n} rows",
                    read.0
                ));
            }
        }
        self.data = data;
        self.group += 1;
        self.at = 0;
        self.len = n;
        Ok(())
    }

    /// Reads the next row into `rec` as the CSV table writes it; `false` after the last.
    pub fn read_record(&mut self, rec: &mut csv::StringRecord) -> Result<bool, String> {
        while self.at == self.len {
            if self.group == self.file.metadata().num_row_groups() {
                return Ok(false);
            }
            self.load()?;
        }
        let (k, mut s) = (self.at, String::new());
        rec.clear();
        for d in &self.data {
            s.clear();
            match d {
                Data::Int(v) => write!(s, "{}", v[k]).unwrap_or(()),
                Data::Double(v) => {
                    if let Some(x) = v[k] {
                        write!(s, "{x}").unwrap_or(())
                    }
                }
                Data::Bool(v) => write!(s, "{}", v[k]).unwrap_or(()),
                Data::Str(v) => {
                    if let Some(b) = &v[k] {
                        let t = b.as_utf8().map_err(|_| {
                            format!("row {}: a string that is not UTF-8", self.row + 1)
                        })?;
                        s.push_str(t);
                    }
                }
            }
            rec.push_field(&s);
        }
        self.at += 1;
        self.row += 1;
        Ok(true)
    }
}

/// A nullable column's values (`values` holding the non-null ones in order) one per row;
/// a required column's as they are.
fn spread<T>(values: Vec<T>, def: &[i16], n: usize) -> Vec<Option<T>> {
    if def.is_empty() {
        return values.into_iter().map(Some).collect();
    }
    let mut it = values.into_iter();
    def.iter()
        .take(n)
        .map(|&d| if d > 0 { it.next() } else { None })
        .collect()
}
