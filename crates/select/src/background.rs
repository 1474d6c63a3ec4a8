//! [`BackgroundSelector`]: any [`SkillSelector`] run on a worker thread behind the non-blocking
//! [`SelectionService`] trait, so a slow selector (a VLM over HTTP) never stalls the control loop.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::thread::JoinHandle;

use nestdex_core::{Error, ImageView, Result, SelectionService, SkillId, SkillSelector};

/// One selection request: owned copies of the image and the descriptions.
struct Request {
    seq: u64,
    width: usize,
    height: usize,
    rgb: Vec<u8>,
    descriptions: Vec<String>,
}

/// What the worker sends back.
enum Answer {
    /// The selector answered request `seq`.
    Done { seq: u64, result: Result<SkillId> },
    /// The selector panicked on request `seq`; the worker has stopped.
    Panicked { seq: u64, message: String },
}

/// Flags shared with the worker for a non-blocking shutdown.
#[derive(Default)]
struct Shared {
    /// Set by `Drop`: the worker takes no further request.
    shutdown: AtomicBool,
    /// Set by the worker while it runs a request.
    busy: AtomicBool,
}

/// A [`SelectionService`] running a [`SkillSelector`] on its own worker thread.
///
/// * [`begin`](SelectionService::begin) copies the image and the descriptions into a request
///   and sends it to the worker over a channel: it never waits for the selector.
/// * [`poll`](SelectionService::poll) only looks at the answer channel: `Ok(None)` while
///   pending, the answer once, then [`Error::State`] until the next `begin`.
/// * A `begin` while a request is pending replaces it: requests carry a sequence number and
///   an answer to an older request is discarded. Requests queued behind the running one are
///   skipped in favour of the newest, so a burst of `begin`s costs at most one stale call.
/// * A panic inside the selector is caught on the worker and becomes the error of the request
///   that caused it; the worker then stops (the selector is not reused after a panic) and later
///   `begin` calls report that panic.
/// * Dropping never blocks on the selector: it tells the worker to stop, joins it when it is
///   idle (which takes microseconds), and otherwise detaches it: a detached worker finishes
///   the one request it is running (bounded by the selector's own timeout, for
///   `VlmSelector` `(1 + retries) · timeout_s`), drops the selector and exits without
///   taking another request.
///
/// ```
/// use std::time::{Duration, Instant};
/// use nestdex_core::{ImageView, SelectionService, SkillId};
/// use nestdex_select::{BackgroundSelector, ScriptedSelector};
///
/// let mut sel = BackgroundSelector::new(ScriptedSelector::new(vec![SkillId(1)]))?;
/// let px = vec![0u8; 4 * 4 * 3];
/// sel.begin(&ImageView::new(4, 4, &px)?, &["grasp the bottle", "press the button"])?;
/// let deadline = Instant::now() + Duration::from_secs(5);
/// let id = loop {
///     // The control loop would do one cycle of work per poll.
///     if let Some(id) = sel.poll()? {
///         break id;
///     }
///     assert!(Instant::now() < deadline, "no answer");
///     std::thread::sleep(Duration::from_millis(1));
/// };
/// assert_eq!(id, SkillId(1));
/// assert!(sel.poll().is_err()); // the answer is handed out once
/// # Ok::<(), nestdex_core::Error>(())
/// ```
pub struct BackgroundSelector<S: SkillSelector + Send + 'static> {
    requests: Option<Sender<Request>>,
    answers: Receiver<Answer>,
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
    /// Sequence number of the latest request.
    seq: u64,
    /// The request whose answer `poll` is waiting for.
    pending: Option<u64>,
    /// Why the worker stopped, once it has.
    dead: Option<String>,
    _selector: std::marker::PhantomData<fn(S)>,
}

impl<S: SkillSelector + Send + 'static> std::fmt::Debug for BackgroundSelector<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BackgroundSelector")
            .field("seq", &self.seq)
            .field("pending", &self.pending)
            .field("dead", &self.dead)
            .finish_non_exhaustive()
    }
}

fn panic_text(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a non-text panic payload".to_string()
    }
}

fn run_worker<S: SkillSelector>(
    mut selector: S,
    requests: Receiver<Request>,
    answers: Sender<Answer>,
    shared: Arc<Shared>,
) {
    while let Ok(mut req) = requests.recv() {
        // Only the newest queued request matters; older ones were replaced.
        while let Ok(newer) = requests.try_recv() {
            req = newer;
        }
        // Busy first, then the shutdown check (both SeqCst): `Drop` sets shutdown, then reads
        // busy, so either it sees this request running (and detaches) or this check sees the
        // shutdown (and the worker exits at once). It never joins a worker that is running a
        // request.
        shared.busy.store(true, Ordering::SeqCst);
        if shared.shutdown.load(Ordering::SeqCst) {
            break;
        }
        let seq = req.seq;
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let image = ImageView::new(req.width, req.height, &req.rgb)?;
            let descriptions: Vec<&str> = req.descriptions.iter().map(String::as_str).collect();
            selector.select(&image, &descriptions)
        }));
        match outcome {
            Ok(result) => {
                // The receiver is gone when the selector was dropped meanwhile: nothing to do.
                let _ = answers.send(Answer::Done { seq, result });
            }
            Err(payload) => {
                let message = panic_text(payload.as_ref());
                let _ = answers.send(Answer::Panicked { seq, message });
                break;
            }
        }
        shared.busy.store(false, Ordering::SeqCst);
    }
    shared.busy.store(false, Ordering::SeqCst);
}

impl<S: SkillSelector + Send + 'static> BackgroundSelector<S> {
    /// Starts the worker thread (named `nestdex-select`) owning `selector`.
    pub fn new(selector: S) -> Result<Self> {
        let (req_tx, req_rx) = mpsc::channel::<Request>();
        let (ans_tx, ans_rx) = mpsc::channel::<Answer>();
        let shared = Arc::new(Shared::default());
        let worker_shared = Arc::clone(&shared);
        let worker = std::thread::Builder::new()
            .name("nestdex-select".into())
            .spawn(move || run_worker(selector, req_rx, ans_tx, worker_shared))
            .map_err(|e| Error::backend("starting the skill-selection worker thread", e))?;
        Ok(BackgroundSelector {
            requests: Some(req_tx),
            answers: ans_rx,
            shared,
            worker: Some(worker),
            seq: 0,
            pending: None,
            dead: None,
            _selector: std::marker::PhantomData,
        })
    }

    /// True while a request has been begun and its answer not yet returned by `poll`.
    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }

    fn dead_error(&self) -> Error {
        match &self.dead {
            Some(m) => Error::State(format!(
                "the skill-selection worker stopped: the selector panicked: {m}"
            )),
            None => Error::State("the skill-selection worker thread stopped unexpectedly".into()),
        }
    }
}

impl<S: SkillSelector + Send + 'static> SelectionService for BackgroundSelector<S> {
    fn begin(&mut self, image: &ImageView<'_>, descriptions: &[&str]) -> Result<()> {
        if self.dead.is_some() {
            return Err(self.dead_error());
        }
        // Check here what the worker would reject, so the error comes at once.
        let image = ImageView::new(image.width, image.height, image.rgb)?;
        let seq = self.seq + 1;
        let req = Request {
            seq,
            width: image.width,
            height: image.height,
            rgb: image.rgb.to_vec(),
            descriptions: descriptions.iter().map(|d| d.to_string()).collect(),
        };
        let sent = self
            .requests
            .as_ref()
            .is_some_and(|tx| tx.send(req).is_ok());
        if !sent {
            // The worker is gone; collect its last words if it left any.
            while let Ok(a) = self.answers.try_recv() {
                if let Answer::Panicked { message, .. } = a {
                    self.dead = Some(message);
                }
            }
            self.pending = None;
            return Err(self.dead_error());
        }
        self.seq = seq;
        self.pending = Some(seq);
        Ok(())
    }

    fn poll(&mut self) -> Result<Option<SkillId>> {
        let Some(want) = self.pending else {
            return Err(Error::State(
                "skill selection polled with no request started".into(),
            ));
        };
        loop {
            match self.answers.try_recv() {
                Ok(Answer::Done { seq, result }) => {
                    if seq == want {
                        self.pending = None;
                        return result.map(Some);
                    }
                    // An answer to a replaced request: discarded.
                }
                Ok(Answer::Panicked { seq, message }) => {
                    self.dead = Some(message);
                    if seq == want {
                        self.pending = None;
                        return Err(self.dead_error());
                    }
                }
                Err(TryRecvError::Empty) => return Ok(None),
                Err(TryRecvError::Disconnected) => {
                    self.pending = None;
                    return Err(self.dead_error());
                }
            }
        }
    }
}

impl<S: SkillSelector + Send + 'static> Drop for BackgroundSelector<S> {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        // Closing the request channel wakes an idle worker, which then exits.
        self.requests = None;
        if let Some(worker) = self.worker.take() {
            if self.shared.busy.load(Ordering::SeqCst) {
                // Running a request: detach; it exits after that request (see the type docs).
                drop(worker);
            } else {
                let _ = worker.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::RecvTimeoutError;
    use std::time::{Duration, Instant};

    /// Answers `SkillId(descriptions.len() - 1)` after `delay`; panics on a description "panic";
    /// reports its own drop.
    struct Slow {
        delay: Duration,
        calls: Arc<std::sync::atomic::AtomicUsize>,
        dropped: Option<Sender<()>>,
    }

    impl SkillSelector for Slow {
        fn select(&mut self, _image: &ImageView<'_>, descriptions: &[&str]) -> Result<SkillId> {
            self.calls.fetch_add(1, Ordering::SeqCst);
            std::thread::sleep(self.delay);
            if descriptions.contains(&"panic") {
                panic!("scripted panic in the selector");
            }
            if descriptions.is_empty() {
                return Err(Error::Insufficient("no descriptions".into()));
            }
            Ok(SkillId(descriptions.len() - 1))
        }
    }

    impl Drop for Slow {
        fn drop(&mut self) {
            if let Some(tx) = self.dropped.take() {
                let _ = tx.send(());
            }
        }
    }

    fn slow(delay_ms: u64) -> (Slow, Arc<std::sync::atomic::AtomicUsize>, Receiver<()>) {
        let calls = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let (tx, rx) = mpsc::channel();
        (
            Slow {
                delay: Duration::from_millis(delay_ms),
                calls: Arc::clone(&calls),
                dropped: Some(tx),
            },
            calls,
            rx,
        )
    }

    fn wait<S: SkillSelector + Send + 'static>(
        sel: &mut BackgroundSelector<S>,
        limit: Duration,
    ) -> Result<SkillId> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(id) = sel.poll()? {
                return Ok(id);
            }
            assert!(Instant::now() < deadline, "no answer within {limit:?}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    const PX: [u8; 12] = [0; 12];

    #[test]
    fn answers_without_blocking_and_once() {
        let (s, calls, _dropped) = slow(100);
        let mut sel = BackgroundSelector::new(s).unwrap();
        assert!(sel.poll().unwrap_err().to_string().contains("no request"));
        let img = ImageView::new(2, 2, &PX).unwrap();
        let t = Instant::now();
        sel.begin(&img, &["a", "b", "c"]).unwrap();
        assert_eq!(sel.poll().unwrap(), None);
        assert!(t.elapsed() < Duration::from_millis(50), "{:?}", t.elapsed());
        assert!(sel.is_pending());
        assert_eq!(wait(&mut sel, Duration::from_secs(5)).unwrap(), SkillId(2));
        assert!(t.elapsed() >= Duration::from_millis(100));
        assert!(!sel.is_pending());
        assert!(sel.poll().is_err());
        assert_eq!(calls.load(Ordering::SeqCst), 1);
        // Selector errors come through poll.
        sel.begin(&img, &[]).unwrap();
        let e = wait(&mut sel, Duration::from_secs(5))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no descriptions"), "{e}");
    }

    #[test]
    fn a_new_begin_discards_the_older_answer() {
        let (s, calls, _dropped) = slow(200);
        let mut sel = BackgroundSelector::new(s).unwrap();
        let img = ImageView::new(2, 2, &PX).unwrap();
        sel.begin(&img, &["a", "b", "c", "d"]).unwrap(); // would answer 3
        let t = Instant::now();
        while calls.load(Ordering::SeqCst) == 0 {
            // Wait until the worker is running it.
            assert!(t.elapsed() < Duration::from_secs(5));
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(sel.poll().unwrap(), None);
        sel.begin(&img, &["a", "b"]).unwrap(); // replaced by this one: 1
        sel.begin(&img, &["a"]).unwrap(); // and this one: 0
        assert_eq!(wait(&mut sel, Duration::from_secs(5)).unwrap(), SkillId(0));
        // The first ran (it had started), the second was skipped in the queue.
        assert_eq!(calls.load(Ordering::SeqCst), 2);
    }

    #[test]
    fn a_panic_becomes_an_error_not_a_hang() {
        let (s, _calls, dropped) = slow(0);
        let mut sel = BackgroundSelector::new(s).unwrap();
        let img = ImageView::new(2, 2, &PX).unwrap();
        sel.begin(&img, &["panic"]).unwrap();
        let e = wait(&mut sel, Duration::from_secs(5))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("panicked") && e.contains("scripted panic"),
            "{e}"
        );
        // The worker stopped and dropped its selector; later requests say why.
        dropped.recv_timeout(Duration::from_secs(5)).unwrap();
        let e = sel.begin(&img, &["a"]).unwrap_err().to_string();
        assert!(e.contains("scripted panic"), "{e}");
    }

    #[test]
    fn drop_joins_an_idle_worker_and_detaches_a_busy_one() {
        // Idle: the worker has exited (and dropped the selector) when drop returns.
        let (s, _calls, dropped) = slow(0);
        let sel = BackgroundSelector::new(s).unwrap();
        drop(sel);
        assert_eq!(dropped.try_recv(), Ok(()));

        // Busy: drop returns at once; the worker finishes its request, then exits.
        let (s, calls, dropped) = slow(300);
        let mut sel = BackgroundSelector::new(s).unwrap();
        let img = ImageView::new(2, 2, &PX).unwrap();
        sel.begin(&img, &["a"]).unwrap();
        let t = Instant::now();
        while calls.load(Ordering::SeqCst) == 0 {
            assert!(t.elapsed() < Duration::from_secs(5));
            std::thread::sleep(Duration::from_millis(1));
        }
        sel.begin(&img, &["a", "b"]).unwrap(); // queued, never run
        let t = Instant::now();
        drop(sel);
        assert!(t.elapsed() < Duration::from_millis(50), "{:?}", t.elapsed());
        assert_eq!(
            dropped.recv_timeout(Duration::from_millis(10)),
            Err(RecvTimeoutError::Timeout)
        );
        dropped.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(calls.load(Ordering::SeqCst), 1);
    }
}
