//! Per-run tables (`instances.csv` or `instances.parquet`, a shard's, a checkpoint's
//! chunks) written and read one instance at a time, and [`Tables`]: a study's runs spread
//! over such tables, read back in instance order as an `analysis::stream` source, never
//! held whole. Both formats go through a row's CSV text (`csv::StringRecord`), checked and
//! copied the same way; `columnar` maps it to and from Parquet's typed columns.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::columnar::{ParquetRows, ParquetWriter};
use super::columns::{header, value_cells, value_columns};
use super::error::LoadError;
use crate::analysis::stream::RunSource;
use crate::model::Metrics;
use crate::model::metrics::{Kind, METRICS};
use crate::study::Study;
use crate::study::jobs::Instances;

/// The form of a results folder's per-run table (`--instances`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// `instances.csv`.
    Csv,
    /// `instances.parquet` (Apache Parquet, Snappy-compressed).
    Parquet,
    /// No per-run table: the aggregates are saved instead (`aggregates.json`).
    None,
}

impl Format {
    /// Every form, in the order a folder is searched for its table.
    pub const ALL: [Format; 3] = [Format::Csv, Format::Parquet, Format::None];

    /// The table's file name in a results or shard folder (`None` for [`Format::None`]).
    pub fn file(self) -> Option<&'static str> {
        match self {
            Format::Csv => Some("instances.csv"),
            Format::Parquet => Some("instances.parquet"),
            Format::None => None,
        }
    }

    /// As `--instances` and the manifest name it.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Parquet => "parquet",
            Format::None => "none",
        }
    }

    /// The form of the table at `path`, by its extension.
    pub fn of_path(path: &Path) -> Format {
        match path.extension().and_then(|e| e.to_str()) {
            Some("parquet") => Format::Parquet,
            _ => Format::Csv,
        }
    }
}

/// Writes a per-run table, instance after instance.
pub struct RowWriter<'a, W: Write + Send> {
    study: &'a Study,
    sink: Sink<W>,
    rec: csv::StringRecord,
}

enum Sink<W: Write + Send> {
    Csv(csv::Writer<W>),
    Parquet(ParquetWriter<W>),
}

impl<'a, W: Write + Send> RowWriter<'a, W> {
    /// A table in `format` (CSV or Parquet) written to `w`.
    pub fn new(study: &'a Study, format: Format, w: W) -> std::io::Result<Self> {
        let sink = match format {
            Format::Parquet => Sink::Parquet(ParquetWriter::new(study, w)?),
            _ => {
                let mut w = csv::Writer::from_writer(w);
                w.write_record(header(study))?;
                Sink::Csv(w)
            }
        };
        Ok(RowWriter {
            study,
            sink,
            rec: csv::StringRecord::new(),
        })
    }

    fn put(&mut self, rec: &csv::StringRecord) -> std::io::Result<()> {
        match &mut self.sink {
            Sink::Csv(w) => Ok(w.write_record(rec)?),
            Sink::Parquet(w) => w.push(rec),
        }
    }

    /// The rows of instance `i`: `runs` holds its run with each controller, in order.
    pub fn write(&mut self, i: u64, runs: &[Metrics]) -> std::io::Result<()> {
        let s = self.study;
        let (cell, sample) = (s.cell_of(i), s.sample_of(i));
        let values = value_cells(s, cell, sample);
        let mut rec = std::mem::take(&mut self.rec);
        for (c, m) in s.controllers.iter().zip(runs) {
            rec.clear();
            rec.push_field(&i.to_string());
            rec.push_field(&cell.to_string());
            rec.push_field(&sample.to_string());
            rec.push_field(c.name());
            for v in &values {
                rec.push_field(v);
            }
            for d in &METRICS {
                rec.push_field(&d.cell(m));
            }
            self.put(&rec)?;
        }
        self.rec = rec;
        Ok(())
    }

    /// Rows as read from another per-run table of the same study (`RowReader::rows`),
    /// written as they are: the text this writer would make of them.
    pub fn copy(&mut self, rows: &[csv::StringRecord]) -> std::io::Result<()> {
        rows.iter().try_for_each(|r| self.put(r))
    }

    pub fn finish(self) -> std::io::Result<W> {
        match self.sink {
            Sink::Csv(mut w) => {
                w.flush()?;
                w.into_inner().map_err(|e| e.into_error())
            }
            Sink::Parquet(w) => w.finish(),
        }
    }
}

/// The error of a row beyond the instances a table must hold.
const TOO_MANY_ROWS: &str =
    "more rows than this folder's share of the study: the table does not match study.toml";

/// Reads a per-run table (CSV or Parquet, by its extension) that must hold exactly the
/// runs of `instances`, in order, each with every controller of the study, instance after
/// instance.
pub struct RowReader {
    path: PathBuf,
    src: Source,
    head: csv::StringRecord,
    rec: csv::StringRecord,
    /// The last instance's rows, as read.
    rows: Vec<csv::StringRecord>,
    metric_cols: Vec<usize>,
    instance_col: usize,
    controller_col: usize,
    /// `cell`, `sample`, then the value columns.
    checked_cols: Vec<usize>,
    duration: f64,
    /// The divergence threshold: a bounded run's errors stay within it.
    e_fail: f64,
    instances: Instances,
    /// Instances read so far.
    k: u64,
    /// The CSV line (or the Parquet row, from 1) last read.
    line: u64,
}

enum Source {
    Csv(csv::Reader<std::io::BufReader<std::fs::File>>),
    Parquet(Box<ParquetRows>),
}

impl RowReader {
    /// Opens the table at `path`.
    pub fn open(path: &Path, study: &Study, instances: Instances) -> Result<Self, LoadError> {
        let f =
            super::folder::open_regular(path).map_err(|e| LoadError::Io(path.to_path_buf(), e))?;
        let bad = |msg: String| LoadError::Bad(path.to_path_buf(), msg);
        let (src, head, line) = match Format::of_path(path) {
            Format::Parquet => {
                let p = ParquetRows::new(f, study).map_err(bad)?;
                let head = p.header();
                (Source::Parquet(Box::new(p)), head, 0)
            }
            _ => {
                let mut rd =
                    csv::Reader::from_reader(std::io::BufReader::with_capacity(1 << 16, f));
                let head = rd
                    .headers()
                    .map_err(|e| bad(format!("line 1: {e}")))?
                    .clone();
                // The columns in the order the tool writes them: the rows are copied as read.
                let want = header(study);
                if head.iter().ne(want.iter().map(String::as_str)) {
                    return Err(bad(format!(
                        "line 1: its columns are not those mc-study writes for study.toml, in its order ([{}]): the table was edited or is from another study",
                        want.join(", ")
                    )));
                }
                (Source::Csv(rd), head, 1)
            }
        };
        let col = |name: &str| {
            head.iter()
                .position(|h| h == name)
                .ok_or_else(|| bad(format!("line 1: no column `{name}`")))
        };
        let metric_cols = METRICS
            .iter()
            .map(|d| col(d.name))
            .collect::<Result<_, _>>()?;
        let mut checked_cols = vec![col("cell")?, col("sample")?];
        for k in value_columns(study) {
            checked_cols.push(col(&k)?);
        }
        Ok(RowReader {
            path: path.to_path_buf(),
            instance_col: col("instance")?,
            controller_col: col("controller")?,
            metric_cols,
            checked_cols,
            head,
            src,
            rec: csv::StringRecord::new(),
            rows: Vec::new(),
            duration: study.nominal.get(crate::study::P::DURATION),
            e_fail: study.nominal.get(crate::study::P::E_FAIL),
            instances,
            k: 0,
            line,
        })
    }

    /// Reads the next row into `self.rec`; `false` after the last.
    fn read(&mut self) -> Result<bool, LoadError> {
        let more = match &mut self.src {
            Source::Csv(rd) => match rd.read_record(&mut self.rec) {
                Ok(more) => {
                    self.line += 1;
                    if let Some(p) = self.rec.position() {
                        self.line = p.line();
                    }
                    more
                }
                Err(e) => return Err(self.bad(e.to_string())),
            },
            Source::Parquet(p) => {
                let more = p.read_record(&mut self.rec);
                self.line = p.row + u64::from(more.is_err());
                more.map_err(|e| self.bad(e))?
            }
        };
        Ok(more)
    }

    fn bad(&self, msg: String) -> LoadError {
        let at = match self.src {
            Source::Csv(_) => "line",
            Source::Parquet(_) => "row",
        };
        LoadError::Bad(self.path.clone(), format!("{at} {}: {msg}", self.line))
    }

    /// Reads the runs of the next instance into `out` and returns the instance. With
    /// `check`, also that its cell, sample, swept values and draws are the study's.
    pub fn next(
        &mut self,
        study: &Study,
        check: bool,
        out: &mut Vec<Metrics>,
    ) -> Result<u64, LoadError> {
        out.clear();
        let nc = study.controllers.len() as u64;
        if self.k >= self.instances.len {
            return Err(self.bad(TOO_MANY_ROWS.into()));
        }
        let want_i = self.instances.get(self.k);
        let mut expect: Option<Vec<String>> = None;
        for (ci, c) in study.controllers.iter().enumerate() {
            if !self.read()? {
                let runs = self.k * nc + ci as u64;
                return Err(LoadError::Bad(
                    self.path.clone(),
                    format!(
                        "{runs} runs, but study.toml has {} here: the table is truncated or from another study",
                        self.instances.len * nc
                    ),
                ));
            }
            let want_c = c.name();
            if self.rec.get(self.instance_col) != Some(&want_i.to_string())
                || self.rec.get(self.controller_col) != Some(want_c)
            {
                return Err(self.bad(format!(
                    "expected instance {want_i} with controller {want_c}: the table does not match study.toml"
                )));
            }
            if check {
                // The instance's own cell, sample, swept values and draws, as the study
                // makes them.
                let expect = expect.get_or_insert_with(|| {
                    let (cell, sample) = (study.cell_of(want_i), study.sample_of(want_i));
                    let mut v = vec![cell.to_string(), sample.to_string()];
                    v.extend(value_cells(study, cell, sample));
                    v
                });
                for (&col, want) in self.checked_cols.iter().zip(expect.iter()) {
                    if self.rec.get(col) != Some(want.as_str()) {
                        return Err(self.bad(format!(
                            "column {}: `{}`, but the study makes {want} for instance {want_i}: the table was edited or is from another study",
                            self.head.get(col).unwrap_or("?"),
                            self.rec.get(col).unwrap_or(""),
                        )));
                    }
                }
            }
            let m = parse_metrics(&self.rec, &self.metric_cols, self.duration, self.e_fail)
                .map_err(|msg| self.bad(msg))?;
            out.push(m);
            if self.rows.len() <= ci {
                self.rows.push(csv::StringRecord::new());
            }
            std::mem::swap(&mut self.rec, &mut self.rows[ci]);
        }
        self.k += 1;
        Ok(want_i)
    }

    /// The rows of the instance [`Self::next`] read last, as read.
    pub fn rows(&self) -> &[csv::StringRecord] {
        &self.rows
    }

    /// Ends the table: every instance is read, and there is nothing after them.
    pub fn finish(mut self) -> Result<(), LoadError> {
        if self.k < self.instances.len {
            return Err(self.bad(format!(
                "{} of {} instances read: the table is truncated",
                self.k, self.instances.len
            )));
        }
        if self.read()? {
            return Err(self.bad(TOO_MANY_ROWS.into()));
        }
        Ok(())
    }
}

/// One run's metrics from its row, checked: flags `true`/`false`, numbers in range (a
/// bounded run's joint errors within the divergence threshold `e_fail`, so its `ub_*` at
/// most `e_fail` and its ISE at most `duration · e_fail²`, to float32 rounding), and
/// complete, or those of a diverged run.
fn parse_metrics(
    rec: &csv::StringRecord,
    cols: &[usize],
    duration: f64,
    e_fail: f64,
) -> Result<Metrics, String> {
    let slack = 1.0 + 1e-5;
    let mut m = Metrics::default();
    for (d, &k) in METRICS.iter().zip(cols) {
        let s = rec.get(k).unwrap_or("");
        let x = match d.kind {
            Kind::Flag => match s {
                "true" => Some(1.0),
                "false" => Some(0.0),
                other => {
                    return Err(format!("{} must be true or false, found {other:?}", d.name));
                }
            },
            _ if s.is_empty() => {
                if d.kind == Kind::Always {
                    return Err(format!("empty {}", d.name));
                }
                None
            }
            _ => {
                let x = s
                    .parse::<f64>()
                    .map_err(|_| format!("`{s}` is not a number in column {}", d.name))?;
                let hi = match d.name {
                    "sat_frac" => 1.0,
                    "diverged_at" => duration,
                    _ => f64::MAX,
                };
                if !(x >= 0.0 && x <= hi) {
                    let range = if hi == f64::MAX {
                        "a finite number ≥ 0".to_string()
                    } else {
                        format!("a number in [0, {}]", crate::study::params::num_text(hi))
                    };
                    return Err(format!(
                        "column {}: `{s}` is not a valid value (expected {range})",
                        d.name
                    ));
                }
                Some(x)
            }
        };
        d.set(&mut m, x);
    }
    // The norm's bound is at least each joint's (to float32 rounding).
    if let (Some(ub), [Some(a), Some(b)]) = (m.ub, m.ub_j)
        && ub * slack < a.max(b)
    {
        return Err(format!(
            "column ub: {ub:e} is below ub_1 = {a:e} or ub_2 = {b:e}, where the bound of ||e|| is at least each joint's: the table was edited"
        ));
    }
    // A bounded run never left the threshold.
    if !m.diverged {
        for d in METRICS {
            let hi = match d.name {
                "ub" | "ub_1" | "ub_2" => e_fail * slack,
                "ise_1" | "ise_2" => duration * e_fail * e_fail * slack,
                _ => continue,
            };
            if let Some(x) = d.get(&m).filter(|&x| x > hi) {
                return Err(format!(
                    "column {}: {x:e} for a run that did not diverge, beyond what a run within the divergence threshold sim.e_fail = {e_fail} rad can reach ({hi:e}): the table was edited",
                    d.name
                ));
            }
        }
    }
    for (d, &k) in METRICS.iter().zip(cols) {
        let empty = rec.get(k).unwrap_or("").is_empty();
        let ok = match d.kind {
            Kind::Bound => empty == m.diverged,
            Kind::WhenDiverged => empty != m.diverged,
            _ => true,
        };
        if !ok {
            return Err(format!(
                "column {}: {} for a run that {}",
                d.name,
                if empty { "empty" } else { "a value" },
                if m.diverged {
                    "diverged"
                } else {
                    "did not diverge"
                }
            ));
        }
    }
    Ok(m)
}

/// A study's runs in per-run tables: `parts`, each the path of a table and the instances
/// it holds. Interleaved, part `j` of `n` holds positions `j, j + n, …` of `all` (the
/// shards of a study, the chunks of a checkpoint) and a pass reads them in `all`'s order;
/// otherwise a pass reads the parts one after the other.
pub struct Tables<'a> {
    pub study: &'a Study,
    pub parts: Vec<(PathBuf, Instances)>,
    pub interleaved: bool,
}

impl<'a> Tables<'a> {
    /// The parts of `all` dealt over `paths` (part `j` holding `all.every(j, n)`).
    pub fn interleaved(study: &'a Study, all: Instances, paths: Vec<PathBuf>) -> Self {
        let n = paths.len() as u64;
        let parts = paths
            .into_iter()
            .enumerate()
            .map(|(j, p)| (p, all.every(j as u64, n)))
            .collect();
        Tables {
            study,
            parts,
            interleaved: true,
        }
    }

    /// One table holding `instances`.
    pub fn one(study: &'a Study, path: PathBuf, instances: Instances) -> Self {
        Tables {
            study,
            parts: vec![(path, instances)],
            interleaved: false,
        }
    }
}

/// What is given each instance's rows as read.
pub type RowSink<'a> = dyn FnMut(&[csv::StringRecord]) + 'a;

impl Tables<'_> {
    /// A pass, as [`RunSource::pass`], with `rows` given each instance's rows as read.
    pub fn read(
        &self,
        first: bool,
        f: &mut dyn FnMut(u64, &[Metrics]),
        mut rows: Option<&mut RowSink<'_>>,
    ) -> Result<(), LoadError> {
        let s = self.study;
        let mut buf = Vec::with_capacity(s.controllers.len());
        if !self.interleaved {
            for (p, inst) in &self.parts {
                let mut r = RowReader::open(p, s, *inst)?;
                for _ in 0..inst.len {
                    let i = r.next(s, first, &mut buf)?;
                    if let Some(g) = rows.as_mut() {
                        g(r.rows());
                    }
                    f(i, &buf);
                }
                r.finish()?;
            }
            return Ok(());
        }
        if self.parts.len() > 64 {
            raise_open_files();
        }
        let mut readers = self
            .parts
            .iter()
            .map(|(p, inst)| RowReader::open(p, s, *inst))
            .collect::<Result<Vec<_>, _>>()?;
        let total: u64 = self.parts.iter().map(|(_, i)| i.len).sum();
        let n = readers.len();
        for q in 0..total {
            let r = &mut readers[(q % n as u64) as usize];
            let i = r.next(s, first, &mut buf)?;
            if let Some(g) = rows.as_mut() {
                g(r.rows());
            }
            f(i, &buf);
        }
        readers.into_iter().try_for_each(RowReader::finish)
    }
}

impl Tables<'_> {
    /// The error of a later pass that read other values than the first.
    fn changed_error(&self) -> LoadError {
        let path = self
            .parts
            .first()
            .map(|(p, _)| p.clone())
            .unwrap_or_default();
        LoadError::Bad(
            path,
            "a later pass over the runs read other values than the first: the table changed while mc-study read it (did another process write it?); run the command again".into(),
        )
    }
}

impl RunSource for Tables<'_> {
    type Error = LoadError;
    fn pass(&self, first: bool, f: &mut dyn FnMut(u64, &[Metrics])) -> Result<(), LoadError> {
        self.read(first, f, None)
    }
    fn changed(&self) -> LoadError {
        self.changed_error()
    }
}

/// [`Tables`] whose first pass also hands each instance's rows, as read, to `rows` (to copy
/// them into the results folder's table without formatting them again).
pub struct Copying<'a, 'b> {
    pub tables: &'a Tables<'a>,
    pub rows: std::cell::RefCell<&'b mut RowSink<'b>>,
}

impl RunSource for Copying<'_, '_> {
    type Error = LoadError;
    fn pass(&self, first: bool, f: &mut dyn FnMut(u64, &[Metrics])) -> Result<(), LoadError> {
        if first {
            let mut g = self.rows.borrow_mut();
            self.tables.read(true, f, Some(&mut **g))
        } else {
            self.tables.read(false, f, None)
        }
    }
    fn changed(&self) -> LoadError {
        self.tables.changed_error()
    }
}

/// Lets this process open as many files as the system allows it (an interleaved read
/// holds every part open: a study of many chunks or shards).
fn raise_open_files() {
    #[cfg(unix)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: getrlimit/setrlimit with a valid pointer to a local struct.
            unsafe {
                let mut l = libc::rlimit {
                    rlim_cur: 0,
                    rlim_max: 0,
                };
                if libc::getrlimit(libc::RLIMIT_NOFILE, &mut l) == 0 && l.rlim_cur < l.rlim_max {
                    l.rlim_cur = l.rlim_max;
                    libc::setrlimit(libc::RLIMIT_NOFILE, &l);
                }
            }
        });
    }
}
