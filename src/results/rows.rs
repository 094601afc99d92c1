//! Per-run tables (`instances.csv`, a shard's, a checkpoint's chunks) written and read one
//! instance at a time, and [`Tables`]: a study's runs spread over such tables, read back
//! in instance order as an `analysis::stream` source, never held whole.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::read::LoadError;
use super::write::{value_cells, value_columns};
use crate::analysis::stream::RunSource;
use crate::model::Metrics;
use crate::model::metrics::{Kind, METRICS};
use crate::study::Study;
use crate::study::jobs::Instances;

/// The columns of a per-run table.
pub fn header(study: &Study) -> Vec<String> {
    let mut head: Vec<String> = ["instance", "cell", "sample", "controller"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    head.extend(value_columns(study));
    head.extend(METRICS.iter().map(|d| d.name.to_string()));
    head
}

/// Writes a per-run table, instance after instance.
pub struct RowWriter<'a, W: Write> {
    study: &'a Study,
    w: csv::Writer<W>,
}

impl<'a, W: Write> RowWriter<'a, W> {
    pub fn new(study: &'a Study, w: W) -> std::io::Result<Self> {
        let mut w = csv::Writer::from_writer(w);
        w.write_record(header(study))?;
        Ok(RowWriter { study, w })
    }

    /// The rows of instance `i`: `runs` holds its run with each controller, in order.
    pub fn write(&mut self, i: u64, runs: &[Metrics]) -> std::io::Result<()> {
        let s = self.study;
        let (cell, sample) = (s.cell_of(i), s.sample_of(i));
        let values = value_cells(s, cell, sample);
        for (c, m) in s.controllers.iter().zip(runs) {
            let mut row = vec![
                i.to_string(),
                cell.to_string(),
                sample.to_string(),
                c.name().to_string(),
            ];
            row.extend(values.iter().cloned());
            row.extend(METRICS.iter().map(|d| d.cell(m)));
            self.w.write_record(&row)?;
        }
        Ok(())
    }

    /// Rows as read from another per-run table of the same study (`RowReader::rows`),
    /// written as they are: the text this writer would make of them.
    pub fn copy(&mut self, rows: &[csv::StringRecord]) -> std::io::Result<()> {
        for r in rows {
            self.w.write_record(r)?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.w.flush()?;
        self.w.into_inner().map_err(|e| e.into_error())
    }
}

/// The error of a row beyond the instances a table must hold.
const TOO_MANY_ROWS: &str =
    "more rows than this folder's share of the study: the table does not match study.toml";

/// Reads a per-run table that must hold exactly the runs of `instances`, in order, each
/// with every controller of the study, instance after instance.
pub struct RowReader<R: Read> {
    path: PathBuf,
    rd: csv::Reader<R>,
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
    instances: Instances,
    /// Instances read so far.
    k: u64,
    line: u64,
}

impl RowReader<std::io::BufReader<std::fs::File>> {
    /// Opens the table at `path`.
    pub fn open(path: &Path, study: &Study, instances: Instances) -> Result<Self, LoadError> {
        let f = std::fs::File::open(path).map_err(|e| LoadError::Io(path.to_path_buf(), e))?;
        RowReader::new(
            path,
            std::io::BufReader::with_capacity(1 << 16, f),
            study,
            instances,
        )
    }
}

impl<R: Read> RowReader<R> {
    /// Reads the header of the table `r` (named `path` in errors).
    pub fn new(path: &Path, r: R, study: &Study, instances: Instances) -> Result<Self, LoadError> {
        let bad = |msg: String| LoadError::Bad(path.to_path_buf(), format!("line 1: {msg}"));
        let mut rd = csv::Reader::from_reader(r);
        let head = rd.headers().map_err(|e| bad(e.to_string()))?.clone();
        let col = |name: &str| {
            head.iter()
                .position(|h| h == name)
                .ok_or_else(|| bad(format!("no column `{name}`")))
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
            rd,
            rec: csv::StringRecord::new(),
            rows: Vec::new(),
            duration: study.nominal.get(crate::study::P::DURATION),
            instances,
            k: 0,
            line: 1,
        })
    }

    fn bad(&self, msg: String) -> LoadError {
        LoadError::Bad(self.path.clone(), format!("line {}: {msg}", self.line))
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
            let more = self
                .rd
                .read_record(&mut self.rec)
                .map_err(|e| self.bad(e.to_string()))?;
            self.line += 1;
            if !more {
                let runs = self.k * nc + ci as u64;
                return Err(LoadError::Bad(
                    self.path.clone(),
                    format!(
                        "{runs} runs, but study.toml has {} here: the table is truncated or from another study",
                        self.instances.len * nc
                    ),
                ));
            }
            if let Some(p) = self.rec.position() {
                self.line = p.line();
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
            let m = parse_metrics(&self.rec, &self.metric_cols, self.duration)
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
        let more = self
            .rd
            .read_record(&mut self.rec)
            .map_err(|e| self.bad(e.to_string()))?;
        if more {
            self.line += 1;
            return Err(self.bad(TOO_MANY_ROWS.into()));
        }
        Ok(())
    }
}

/// One run's metrics from its row, checked: flags `true`/`false`, numbers in range, and
/// complete, or those of a diverged run.
fn parse_metrics(
    rec: &csv::StringRecord,
    cols: &[usize],
    duration: f64,
) -> Result<Metrics, String> {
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

impl RunSource for Tables<'_> {
    type Error = LoadError;
    fn pass(&self, first: bool, f: &mut dyn FnMut(u64, &[Metrics])) -> Result<(), LoadError> {
        self.read(first, f, None)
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
