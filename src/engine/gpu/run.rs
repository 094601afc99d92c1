//! Integrating a [`Batch`] on an opened device: batches sized to the binding limit, each
//! packed and uploaded on another thread while the previous one runs, cut into dispatches
//! sized from the measured rate, read back and closed into metrics (and traces).

use wgpu::util::DeviceExt;

use super::device::{samples_within, steps_within};
use super::{BATCH_MAX, Dispatch, DispatchStats, Gpu, GpuError};
use crate::engine::Batch;
use crate::engine::layout::{GpuInstance, GpuParams, GpuState, TRACE_COLS};
use crate::engine::pack::{RESUM_SAMPLES, RefTables, metrics, pack};
use crate::model::{Arm, InstanceSpec, Metrics, TraceRow};

/// A batch on the device, ready to dispatch.
struct Prepared {
    n: usize,
    n_trace: usize,
    b_state: wgpu::Buffer,
    b_par: wgpu::Buffer,
    b_trace: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// What every batch of a run shares: its sizes and the reference tables on the device.
struct Shape {
    n_samples: usize,
    /// Lengths of the v and u histories (entries per instance).
    hist: u64,
    uhist: u64,
    /// Instances per batch.
    batch: usize,
    /// The most samples one dispatch may integrate (the driver's loop limit).
    max_len: usize,
    every: usize,
    trace_rows: usize,
    /// `ref_q`, `ref_s`, `ref_dq`, `ref_w`.
    refs: [wgpu::Buffer; 4],
}

/// How the dispatches of a run are going: the last one's rate, the stats so far.
struct Pace {
    /// (instance-samples per second, samples) of the last dispatch.
    rate: Option<(f64, usize)>,
    stats: DispatchStats,
    /// Instances finished.
    done: u64,
}

impl Gpu {
    /// Integrates every job of `batch` and returns their metrics in order.
    pub fn run(&self, batch: &Batch, progress: &dyn Fn(u64)) -> Result<Vec<Metrics>, GpuError> {
        Ok(self.run_traced(batch, progress, 0, 1)?.0)
    }

    /// The states the shader formed at sample 0 for `batch` (one dispatch of no samples).
    pub fn initial_states(&mut self, batch: &Batch) -> Result<Vec<GpuState>, GpuError> {
        let was = std::mem::replace(&mut self.dispatch, Dispatch::InitOnly);
        let r = self.run(batch, &|_| {});
        self.dispatch = was;
        r?;
        Ok(std::mem::take(
            &mut *self.kept.lock().unwrap_or_else(|e| e.into_inner()),
        ))
    }

    /// How the last run was cut into dispatches.
    pub fn last_run_stats(&self) -> DispatchStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Copies `size` bytes of `buf` back to the host.
    fn read(&self, buf: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
        self.read_with(buf, size, |b| b.to_vec())
    }

    /// Copies `size` bytes of `buf` to a mapped staging buffer and hands them to `f`
    /// where they lie (no copy to a vector).
    fn read_with<R>(
        &self,
        buf: &wgpu::Buffer,
        size: u64,
        f: impl FnOnce(&[u8]) -> R,
    ) -> Result<R, GpuError> {
        let dev = &self.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
        enc.copy_buffer_to_buffer(buf, 0, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        dev.poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| GpuError::Readback(e.to_string()))?
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        let out = f(&slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?);
        staging.unmap();
        Ok(out)
    }

    /// As [`Gpu::run`]; the first `trace_n` instances (of the first batch) also return a
    /// trace with one row every `every` samples (`mc-study sim --backend gpu --trace`).
    pub fn run_traced(
        &self,
        batch: &Batch,
        progress: &dyn Fn(u64),
        trace_n: usize,
        every: usize,
    ) -> Result<(Vec<Metrics>, Vec<Vec<TraceRow>>), GpuError> {
        let shape = self.shape(batch, every)?;
        let specs = &batch.specs[..];
        let mut out = Vec::with_capacity(specs.len());
        let mut traces = Vec::new();
        let mut pace = Pace {
            rate: None,
            stats: DispatchStats::default(),
            done: 0,
        };
        let chunks: Vec<&[InstanceSpec]> = specs.chunks(shape.batch).collect();
        let mut kept: Vec<GpuState> = Vec::new();
        let shape = &shape;
        std::thread::scope(|scope| -> Result<(), GpuError> {
            // The next batch is packed and uploaded on another thread while the GPU
            // integrates this one.
            let mut next = chunks
                .first()
                .map(|c| scope.spawn(move || self.prepare(batch, shape, c, trace_n.min(c.len()))));
            for (bi, &chunk) in chunks.iter().enumerate() {
                let (pr, host_s) = next
                    .take()
                    .expect("prepared")
                    .join()
                    .expect("packing does not panic")?;
                pace.stats.host_s += host_s;
                if let Some(&c) = chunks.get(bi + 1) {
                    next = Some(scope.spawn(move || self.prepare(batch, shape, c, 0)));
                }
                self.integrate(batch, shape, &pr, &mut pace, progress)?;
                let t_read = std::time::Instant::now();
                let size = (pr.n * size_of::<GpuState>()) as u64;
                self.read_with(&pr.b_state, size, |bytes| {
                    use rayon::prelude::*;
                    let st: &[GpuState] = bytemuck::cast_slice(bytes);
                    if self.dispatch == Dispatch::InitOnly {
                        kept.extend_from_slice(st);
                    }
                    out.par_extend(
                        st.par_iter()
                            .zip(chunk)
                            .map(|(s, spec)| metrics(s, &batch.sim, spec, &batch.table)),
                    );
                })?;
                pace.stats.host_s += t_read.elapsed().as_secs_f64();
                if pr.n_trace > 0 {
                    traces.extend(self.read_traces(batch, shape, &pr, chunk)?);
                }
                pace.done += pr.n as u64;
                progress(pace.done);
            }
            Ok(())
        })?;
        *self.stats.lock().unwrap_or_else(|e| e.into_inner()) = pace.stats;
        *self.kept.lock().unwrap_or_else(|e| e.into_inner()) = kept;
        Ok((out, traces))
    }

    /// The run's sizes, within the device's limits, and its reference tables uploaded.
    fn shape(&self, batch: &Batch, every: usize) -> Result<Shape, GpuError> {
        let (specs, sim) = (&batch.specs[..], &batch.sim);
        let dev = &self.device;
        let every = every.max(1);
        let n_samples = sim.n_steps / sim.r;
        let RefTables { q, s, dq, w } = RefTables::of(&batch.table);
        let upload = |label: &str, contents: &[u8]| {
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: wgpu::BufferUsages::STORAGE,
            })
        };
        let refs = [
            upload("ref_q", bytemuck::cast_slice(&q)),
            upload("ref_s", bytemuck::cast_slice(&s)),
            upload("ref_dq", bytemuck::cast_slice(&dq)),
            upload("ref_w", bytemuck::cast_slice(&w)),
        ];
        let hist = specs.iter().map(|s| s.controller.d + 1).max().unwrap_or(1) as u64;
        let uhist = specs
            .iter()
            .map(|s| s.delay_steps / sim.r + 2)
            .max()
            .unwrap_or(2) as u64;
        // Batch size from the binding limit (the v history is the largest per-instance buffer).
        let per = (hist.max(uhist) * 8).max(size_of::<GpuInstance>() as u64);
        // At most BATCH_MAX, so a large run is several batches and the next one's packing
        // and upload overlap this one's integration.
        let n_batch = ((self.max_binding / per) as usize).clamp(1, BATCH_MAX);
        // The longest dispatch the driver's loop limit allows.
        let n_obs = specs
            .iter()
            .map(|s| s.controller.observer.n)
            .max()
            .unwrap_or(0) as u64;
        let max_len = match self.loop_budget {
            None => n_samples.max(1),
            Some(b) => samples_within(b, sim.r as u64, n_obs, hist - 1).ok_or_else(|| {
                GpuError::Limit(format!(
                    "{} plant steps per sample (sim.ts / sim.h) are too many for {}: its \
                     shaders stop every loop after 65 535 iterations in all, and at most {} fit",
                    sim.r,
                    self.adapter,
                    steps_within(b, n_obs, hist - 1)
                ))
            })?,
        };
        Ok(Shape {
            n_samples,
            hist,
            uhist,
            batch: n_batch,
            max_len,
            every,
            trace_rows: n_samples.div_ceil(every),
            refs,
        })
    }

    /// Packs a batch's instances (in parallel) and uploads them with its fresh buffers;
    /// the v history is not uploaded: the shader fills it with v_hold at sample 0. Returns
    /// the seconds it took.
    fn prepare(
        &self,
        batch: &Batch,
        shape: &Shape,
        chunk: &[InstanceSpec],
        n_trace: usize,
    ) -> Result<(Prepared, f64), GpuError> {
        use rayon::prelude::*;
        let (dev, table, sim) = (&self.device, &batch.table, &batch.sim);
        let storage = wgpu::BufferUsages::STORAGE;
        let t0 = std::time::Instant::now();
        let n = chunk.len();
        let q0 = [table.q[0].x, table.q[0].y];
        let qd0 = [table.qd[0].x, table.qd[0].y];
        // Only the constants go up: the shader forms the initial state at sample 0.
        let insts: Vec<GpuInstance> = chunk.par_iter().map(|s| pack(s, sim, q0, qd0).0).collect();
        let b_inst = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("inst"),
            contents: bytemuck::cast_slice(&insts),
            usage: storage,
        });
        let empty = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let b_state = empty(
            "state",
            (n * size_of::<GpuState>()) as u64,
            storage | wgpu::BufferUsages::COPY_SRC,
        );
        let b_v = empty("vbuf", shape.hist * n as u64 * 8, storage);
        let b_u = empty("ubuf", shape.uhist * n as u64 * 8, storage);
        let b_par = empty(
            "params",
            size_of::<GpuParams>() as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let b_trace = empty(
            "trace",
            ((n_trace * shape.trace_rows).max(1) * TRACE_COLS * 4) as u64,
            storage | wgpu::BufferUsages::COPY_SRC,
        );
        let [ref_q, ref_s, ref_dq, ref_w] = &shape.refs;
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("step"),
            layout: &self.layout,
            entries: &[
                &b_par, &b_inst, &b_state, &b_v, &b_u, ref_q, ref_s, ref_dq, &b_trace, ref_w,
            ]
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect::<Vec<_>>(),
        });
        let p = Prepared {
            n,
            n_trace,
            b_state,
            b_par,
            b_trace,
            bind,
        };
        Ok((p, t0.elapsed().as_secs_f64()))
    }

    /// Integrates a prepared batch over the whole run, dispatch by dispatch, each sized
    /// from the rate of the one before.
    fn integrate(
        &self,
        batch: &Batch,
        shape: &Shape,
        pr: &Prepared,
        pace: &mut Pace,
        progress: &dyn Fn(u64),
    ) -> Result<(), GpuError> {
        let (dev, sim, n, n_samples) = (&self.device, &batch.sim, pr.n, shape.n_samples);
        let groups = (n as u32).div_ceil(self.workgroup);
        let (gx, gy) = (
            groups.min(self.max_groups_x),
            groups.div_ceil(self.max_groups_x),
        );
        let mut k0 = 0;
        while k0 < n_samples {
            let len = match self.dispatch {
                Dispatch::InitOnly => 0,
                Dispatch::Fixed(k) => k.max(1),
                Dispatch::Timed(target) => match pace.rate {
                    None => 1,
                    Some((r, last)) => ((target * r / n as f64) as usize).clamp(1, 4 * last),
                },
            }
            .min(shape.max_len);
            let k1 = (k0 + len).min(n_samples);
            let params = GpuParams {
                n_inst: n as u32,
                k0: k0 as u32,
                k1: k1 as u32,
                r: sim.r as u32,
                n_window: sim.n_window as u32,
                hist: shape.hist as u32,
                uhist: shape.uhist as u32,
                backlash: batch.backlash as u32,
                h: sim.h as f32,
                e_fail2: (sim.e_fail * sim.e_fail) as f32,
                trace_n: pr.n_trace as u32,
                trace_every: shape.every as u32,
                trace_rows: shape.trace_rows as u32,
                resum: RESUM_SAMPLES,
                _p1: 0,
                _p2: 0,
            };
            self.queue
                .write_buffer(&pr.b_par, 0, bytemuck::bytes_of(&params));
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("step"),
            });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("step"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&self.pipelines[batch.backlash as usize]);
                pass.set_bind_group(0, &pr.bind, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            let t0 = std::time::Instant::now();
            self.queue.submit([enc.finish()]);
            dev.poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| GpuError::Readback(e.to_string()))?;
            // Samples per second per instance, as measured: the next dispatch's size.
            let dt = t0.elapsed().as_secs_f64().max(1e-6);
            pace.rate = Some(((k1 - k0) as f64 * n as f64 / dt, k1 - k0));
            pace.stats.dispatches += 1;
            pace.stats.longest_s = pace.stats.longest_s.max(dt);
            pace.stats.kernel_s += dt;
            if self.dispatch == Dispatch::InitOnly {
                break;
            }
            k0 = k1;
            progress(pace.done + (n * k0 / n_samples) as u64);
        }
        Ok(())
    }

    /// The traces of a batch's first `n_trace` instances, read back and completed on the
    /// host (the end effector's position and its reference).
    fn read_traces(
        &self,
        batch: &Batch,
        shape: &Shape,
        pr: &Prepared,
        chunk: &[InstanceSpec],
    ) -> Result<Vec<Vec<TraceRow>>, GpuError> {
        let (table, sim, rows_n) = (&batch.table, &batch.sim, shape.trace_rows);
        let bytes = self.read(&pr.b_trace, (pr.n_trace * rows_n * TRACE_COLS * 4) as u64)?;
        let v: &[f32] = bytemuck::cast_slice(&bytes);
        let mut traces = Vec::new();
        for (i, spec) in chunk.iter().enumerate().take(pr.n_trace) {
            let arm = Arm::<f64>::new(&spec.arm);
            let rows = (0..rows_n)
                .map(|r| &v[(i * rows_n + r) * TRACE_COLS..(i * rows_n + r + 1) * TRACE_COLS])
                .take_while(|c| c[TRACE_COLS - 1] == 1.0)
                .map(|c| {
                    let f = |j: usize| [c[j] as f64, c[j + 1] as f64];
                    let k = (c[0] as f64 / spec.controller.ts).round() as usize;
                    TraceRow {
                        t: c[0] as f64,
                        q: f(1),
                        q_ref: f(3),
                        y_hat0: f(5),
                        rho0: f(7),
                        v: f(9),
                        u: f(11),
                        ud: f(13),
                        p: {
                            let p = arm.fk(glam::DVec2::from(f(1)));
                            [p.x, p.y]
                        },
                        p_ref: {
                            let p = table.p[(k * sim.r).min(table.p.len() - 1)];
                            [p.x, p.y]
                        },
                    }
                })
                .collect();
            traces.push(rows);
        }
        Ok(traces)
    }
}
