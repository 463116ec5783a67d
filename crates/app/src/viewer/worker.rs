//! The render worker: one background thread that owns a `RenderManager` (and so its caches),
//! takes the newest request from a one-slot mailbox (a newer request replaces an older one that
//! has not started: latest wins), renders it on the rayon pool, tone-maps it and hands the
//! finished frame back. The UI thread never waits for it.
//!
//! A render in flight is cancelled (it stops within about one row's work and leaves nothing
//! partial in the caches) when the worker quits, and when a newer request arrives while it is a
//! full-quality refinement or has run longer than [`STALE_AFTER`]; short previews finish, so a
//! stream of requests during a drag still shows pictures.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A preview that has run this long is cancelled by a newer request.
pub const STALE_AFTER: Duration = Duration::from_millis(500);
/// How long one progressive `path` request adds samples before it shows them.
pub const PATH_BATCH: Duration = Duration::from_millis(250);

use cloudscape::output::tonemap_bytes;
use cloudscape::render::{FrameLayers, FrameProgress};
use cloudscape::{FrameStats, Quality, RenderManager, Scene};
use glam::Vec3;

/// What the UI asks for.
#[derive(Clone, Debug)]
pub struct RenderRequest {
    /// Increasing id; results carry it so the UI can tell which request they answer.
    pub id: u64,
    pub scene: Scene,
    pub quality: Quality,
}

/// A finished frame.
pub struct RenderedFrame {
    pub id: u64,
    pub quality: Quality,
    pub scene: Scene,
    pub image: egui::ColorImage,
    /// Linear radiance (for EXR screenshots).
    pub radiance: Vec<Vec3>,
    /// The layers of a full-quality frame (clouds, their transmittance, terrain, depth) for EXR
    /// screenshots; `None` for previews and path-traced frames.
    pub layers: Option<FrameLayers>,
    pub stats: FrameStats,
}

#[derive(Default)]
struct Mailbox {
    request: Option<RenderRequest>,
    busy: bool,
    quit: bool,
    /// The render in flight: its quality and when it started.
    running: Option<(Quality, Instant)>,
}

struct Shared {
    mailbox: Mutex<Mailbox>,
    /// Set to stop the render in flight.
    cancel: AtomicBool,
    /// Renders cancelled so far (diagnostics and tests).
    cancelled: Arc<std::sync::atomic::AtomicU64>,
    /// How far the render in flight has got.
    progress: FrameProgress,
    wake: Condvar,
    repaint: Mutex<Option<egui::Context>>,
}

/// Handle to the worker thread; dropping it stops and joins the thread.
pub struct RenderWorker {
    shared: Arc<Shared>,
    results: Receiver<RenderedFrame>,
    thread: Option<JoinHandle<()>>,
}

impl RenderWorker {
    pub fn spawn() -> RenderWorker {
        let shared = Arc::new(Shared {
            mailbox: Mutex::new(Mailbox::default()),
            cancel: AtomicBool::new(false),
            cancelled: Arc::new(std::sync::atomic::AtomicU64::new(0)),
            progress: FrameProgress::new(),
            wake: Condvar::new(),
            repaint: Mutex::new(None),
        });
        let (tx, rx) = channel();
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("cloudscape-render".into())
            .spawn(move || worker_loop(&s, &tx))
            .ok();
        RenderWorker {
            shared,
            results: rx,
            thread,
        }
    }

    /// Lets the worker wake the UI when a frame is ready.
    pub fn set_repaint_context(&self, ctx: &egui::Context) {
        if let Ok(mut r) = self.shared.repaint.lock()
            && r.is_none()
        {
            *r = Some(ctx.clone());
        }
    }

    /// Queues a request, replacing any request that has not started yet. Never blocks on a
    /// render in flight.
    pub fn request(&self, req: RenderRequest) {
        if let Ok(mut m) = self.shared.mailbox.lock() {
            m.request = Some(req);
            if let Some((quality, started)) = m.running
                && (quality == Quality::Full || started.elapsed() > STALE_AFTER)
            {
                self.shared.cancel.store(true, Ordering::Relaxed);
            }
        }
        self.shared.wake.notify_one();
    }

    /// The cancellation counter, readable after the worker is gone (tests).
    #[cfg(test)]
    pub fn cancel_counter(&self) -> Arc<std::sync::atomic::AtomicU64> {
        self.shared.cancelled.clone()
    }

    /// The full-quality render in flight once it has run at least `after`: how long it has
    /// run, and the fraction done (when its passes announced their work).
    pub fn slow_render(&self, after: Duration) -> Option<(Duration, Option<f64>)> {
        let m = self.shared.mailbox.lock().ok()?;
        match m.running {
            Some((Quality::Full, started)) if started.elapsed() >= after => {
                Some((started.elapsed(), self.shared.progress.fraction()))
            }
            _ => None,
        }
    }

    /// Stops the render in flight (the user's Cancel); nothing of it is shown.
    pub fn cancel_running(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// How many renders were cancelled so far.
    pub fn cancelled_count(&self) -> u64 {
        self.shared.cancelled.load(Ordering::Relaxed)
    }

    /// Whether a render is running or queued.
    pub fn is_busy(&self) -> bool {
        self.shared
            .mailbox
            .lock()
            .map(|m| m.busy || m.request.is_some())
            .unwrap_or(false)
    }

    /// The newest finished frame since the last call, if any (older ones are dropped).
    pub fn poll(&self) -> Option<RenderedFrame> {
        let mut newest = None;
        while let Ok(f) = self.results.try_recv() {
            newest = Some(f);
        }
        newest
    }
}

impl Drop for RenderWorker {
    fn drop(&mut self) {
        if let Ok(mut m) = self.shared.mailbox.lock() {
            m.quit = true;
            m.request = None;
        }
        self.shared.cancel.store(true, Ordering::Relaxed);
        self.shared.wake.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Niceness of the render threads: the UI thread keeps priority on a 2-core machine, so it
/// stays responsive while both cores render.
const RENDER_NICENESS: i32 = 10;

/// Lowers the calling thread's scheduling priority (Linux: per-thread niceness). Best effort.
fn lower_thread_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid and setpriority have no memory-safety preconditions; a failure only
    // leaves the priority unchanged.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, RENDER_NICENESS);
    }
}

fn worker_loop(shared: &Shared, tx: &Sender<RenderedFrame>) {
    lower_thread_priority();
    let pool = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("cloudscape-render-{i}"))
        .start_handler(|_| lower_thread_priority())
        .build()
        .ok();
    let mut renderer = RenderManager::new();
    // A path-traced frame returns its picture after this much work and the next request
    // continues it: the picture refines while the camera is still, and a new request
    // interrupts it within one pass.
    renderer.path_time_budget = Some(PATH_BATCH);
    loop {
        let req = {
            let Ok(mut m) = shared.mailbox.lock() else {
                return;
            };
            loop {
                if m.quit {
                    return;
                }
                if let Some(r) = m.request.take() {
                    m.busy = true;
                    m.running = Some((r.quality, Instant::now()));
                    shared.cancel.store(false, Ordering::Relaxed);
                    break r;
                }
                m = match shared.wake.wait(m) {
                    Ok(m) => m,
                    Err(_) => return,
                };
            }
        };
        let mut work = || {
            let frame = renderer.render_cancellable(
                &req.scene,
                req.quality,
                &shared.cancel,
                &shared.progress,
            )?;
            let exposure = req.scene.render.exposure as f32;
            let rgb = tonemap_bytes(&frame.radiance, exposure);
            let layers = (req.quality == Quality::Full)
                .then(|| renderer.frame_layers(&req.scene))
                .flatten();
            Some((frame, rgb, layers))
        };
        let done = match &pool {
            Some(p) => p.install(work),
            None => work(),
        };
        let Some((frame, rgb, layers)) = done else {
            shared.cancelled.fetch_add(1, Ordering::Relaxed);
            if let Ok(mut m) = shared.mailbox.lock() {
                m.busy = false;
                m.running = None;
            }
            continue;
        };
        let image = egui::ColorImage::from_rgb([frame.width as usize, frame.height as usize], &rgb);
        let done = RenderedFrame {
            id: req.id,
            quality: req.quality,
            scene: req.scene,
            image,
            radiance: frame.radiance,
            layers,
            stats: frame.stats,
        };
        if let Ok(mut m) = shared.mailbox.lock() {
            m.busy = false;
            m.running = None;
        }
        if tx.send(done).is_err() {
            return;
        }
        if let Ok(r) = shared.repaint.lock()
            && let Some(ctx) = r.as_ref()
        {
            ctx.request_repaint();
        }
    }
}
