//! Many recoveries of many maps at once, their network passes batched.
//!
//! An evaluation recovers every map by several methods and from several initial FOVs. Each
//! recovery is a short chain of network passes whose next pass depends on the last output,
//! and a forward of one cloud costs two to three times its share of a batched forward on a
//! CPU. So [`recover_batched`] runs each recovery of a few maps on its own thread, through
//! [`crate::infer::Pcm::recover_using`] (the code `pcmf infer` runs), and answers their passes from
//! a shared round: a recovery that asks makes its own cloud and waits; once every recovery
//! still running is waiting, the last to arrive runs one forward per network over all the
//! distinct requests. Which requests share a forward, and in which rows, depends only on the
//! recoveries (the requests are sorted), never on timing: the answers are reproducible.
//! Identical requests (two methods starting with the same pass) are computed once.
//!
//! Every forward has the same number of rows (padded), so a request's answer does not
//! depend on which others share its forward: a recovery gives the same bits whichever other
//! recoveries run beside it. A batched forward may still differ from a lone one (`pcmf
//! infer`, one map's views) in the last bit of an output (libtorch picks kernels by shape).

use std::collections::BTreeMap;
use std::sync::{Condvar, Mutex, MutexGuard};

use super::Result;
use super::{summarise, PassError, PassFn, Pcm};
use crate::geometry::camera::view_tangent;
use crate::geometry::camera::Intrinsics;
use crate::sample::{NetworkMap, Task};

/// Rows of one forward at most: a CPU forward costs least per row at 16-32 rows (the
/// `tiny` networks: 20 ms alone, 7-10 ms a row in 16-32), more above (memory-bound).
const FORWARD_ROWS: usize = 32;

/// A pass by what decides its answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Key {
    /// The map's place in the round.
    map: usize,
    task: Task,
    correction: u32,
    k: [u64; 4],
    views: usize,
}

impl Key {
    fn new(map: usize, task: Task, correction: f32, k: &Intrinsics, views: usize) -> Self {
        Self { map, task, correction: correction.to_bits(), k: [k.fx, k.fy, k.cx, k.cy].map(f64::to_bits), views: views.max(1) }
    }
}

/// A pass asked for: its points once made, its answer once run, and who waits for it.
#[derive(Default)]
struct Entry {
    rows: Vec<f32>,
    voxels: usize,
    answer: Option<std::result::Result<(f64, f64, usize), PassError>>,
    waiters: usize,
}

#[derive(Default)]
struct State {
    /// Recoveries still running.
    live: usize,
    /// Recoveries waiting for an unanswered pass (its points made).
    waiting: usize,
    entries: BTreeMap<Key, Entry>,
}

/// The passes of the recoveries of a few maps.
struct Round<'a> {
    pcm: &'a Pcm,
    maps: &'a [&'a NetworkMap],
    state: Mutex<State>,
    answered: Condvar,
    /// Clouds made at once: one per core (each holds buffers the size of its map).
    makers: Permits,
    /// The inbox of the thread that called [`recover_batched`]: every forward of the round
    /// runs there. A forward on whichever recovery came last took its activations from that
    /// thread's allocator arena, whose heaps cannot hold them: fresh pages every time, 8 M
    /// page faults and a third of the time in the kernel on 20 maps; the calling thread
    /// (the main one, for `pcmf eval`) reuses its memory.
    forwards: Mutex<Option<std::sync::mpsc::Sender<Forward>>>,
}

/// A forward asked of the forward thread: the network, its rows, each row's tan(vfov / 2), where the
/// answers go.
type Forward = (Task, Vec<f32>, Vec<f64>, std::sync::mpsc::Sender<Result<Vec<f64>, PassError>>);

/// A counting semaphore.
struct Permits {
    free: Mutex<usize>,
    returned: Condvar,
}

struct Permit<'p>(&'p Permits);

impl Permits {
    fn new(n: usize) -> Self {
        Self { free: Mutex::new(n.max(1)), returned: Condvar::new() }
    }

    fn take(&self) -> Permit<'_> {
        let mut free = self.free.lock().expect("permits lock");
        while *free == 0 {
            free = self.returned.wait(free).expect("permits lock");
        }
        *free -= 1;
        Permit(self)
    }
}

impl Drop for Permit<'_> {
    fn drop(&mut self) {
        *self.0.free.lock().expect("permits lock") += 1;
        self.0.returned.notify_one();
    }
}

impl<'a> Round<'a> {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().expect("round lock")
    }

    /// One pass for one recovery: answered at once if known, else once every live
    /// recovery waits.
    fn pass(&self, map: usize, task: Task, correction: f32, k: &Intrinsics, views: usize) -> Result<(f64, f64, usize)> {
        let key = Key::new(map, task, correction, k, views);
        let mut st = self.lock();
        if let std::collections::btree_map::Entry::Vacant(v) = st.entries.entry(key) {
            // This recovery makes the points, outside the lock (the clouds of a round are
            // made in parallel).
            v.insert(Entry::default());
            drop(st);
            let made = {
                let _permit = self.makers.take();
                self.pcm.pass_points(task, self.maps[map], correction, k, views)
            };
            st = self.lock();
            let waiters = {
                let e = st.entries.get_mut(&key).expect("entry made above");
                match made {
                    Ok((rows, voxels)) => {
                        e.rows = rows;
                        e.voxels = voxels;
                        None
                    }
                    Err(err) => {
                        e.answer = Some(Err(err));
                        Some(e.waiters)
                    }
                }
            };
            if let Some(w) = waiters {
                // Those who came for this pass while it was made are no longer waiting.
                st.waiting -= w;
                self.answered.notify_all();
                self.run_if_all_wait(&mut st);
            }
        }
        if st.entries[&key].answer.is_none() {
            st.waiting += 1;
            st.entries.get_mut(&key).expect("entry").waiters += 1;
            self.run_if_all_wait(&mut st);
            while st.entries[&key].answer.is_none() {
                st = self.answered.wait(st).expect("round lock");
            }
        }
        match st.entries[&key].answer.as_ref().expect("answered") {
            Ok(a) => Ok(*a),
            Err(e) => Err(e.clone().into()),
        }
    }

    /// One forward on the forward thread.
    fn forward(&self, task: Task, rows: Vec<f32>, views: Vec<f64>) -> Result<Vec<f64>, PassError> {
        let (reply, answer) = std::sync::mpsc::channel();
        let sent = self.forwards.lock().expect("forward lock").as_ref().map(|f| f.send((task, rows, views, reply)).is_ok());
        match sent {
            Some(true) => answer.recv().unwrap_or(Err(PassError::Stopped)),
            _ => Err(PassError::Stopped),
        }
    }

    /// A recovery is done (or failed): the others may now all be waiting.
    fn leave(&self) {
        let mut st = self.lock();
        st.live -= 1;
        if st.live == 0 {
            // The last one out closes the forward inbox: the calling thread stops serving.
            self.forwards.lock().expect("forward lock").take();
        }
        self.run_if_all_wait(&mut st);
    }

    /// Runs every unanswered pass once all live recoveries wait for one: one forward per
    /// network, rows in key order.
    fn run_if_all_wait(&self, st: &mut State) {
        if st.live == 0 || st.waiting < st.live {
            return;
        }
        for task in [Task::Shift, Task::Focal] {
            let keys: Vec<Key> = st.entries.iter().filter(|(k, e)| e.answer.is_none() && k.task == task).map(|(k, _)| *k).collect();
            if keys.is_empty() {
                continue;
            }
            // At most FORWARD_ROWS rows a forward: larger batches are memory-bound on a CPU.
            let mut at = 0;
            while at < keys.len() {
                let mut end = at;
                let mut count = 0;
                while end < keys.len() && (end == at || count + keys[end].views <= FORWARD_ROWS) {
                    count += keys[end].views;
                    end += 1;
                }
                let part = &keys[at..end];
                let mut rows: Vec<f32> = part.iter().flat_map(|k| st.entries[k].rows.iter().copied()).collect();
                // Each row's view: tan(vfov / 2) of the map seen with the pass's focal.
                let mut views: Vec<f64> =
                    part.iter().flat_map(|k| std::iter::repeat_n(view_tangent(self.maps[k.map].height as f64, f64::from_bits(k.k[1])), k.views)).collect();
                // Every forward has FORWARD_ROWS rows (the first repeated): libtorch picks its
                // kernels by shape, so at one shape a request's answer does not depend on
                // what it shares the forward with, and an evaluation of some recoveries gives
                // their figures in a full one bit for bit.
                let row_len = rows.len() / count.max(1);
                while rows.len() < FORWARD_ROWS * row_len {
                    rows.extend_from_within(..row_len);
                    views.push(views[0]);
                }
                let outs = self.forward(task, rows, views);
                let mut row = 0;
                for key in part {
                    let e = st.entries.get_mut(key).expect("entry");
                    e.answer = Some(match &outs {
                        Ok(o) => summarise(task, &o[row..row + key.views]).map(|(m, sd)| (m, sd, e.voxels)),
                        Err(err) => Err(err.clone()),
                    });
                    row += key.views;
                    e.rows = Vec::new();
                }
                at = end;
            }
        }
        st.waiting = 0;
        self.answered.notify_all();
    }
}

/// Leaves the round however the recovery ends (a panic included), so the others go on.
struct Member<'r, 'a>(&'r Round<'a>);

impl Drop for Member<'_, '_> {
    fn drop(&mut self) {
        self.0.leave();
    }
}

/// Runs recoveries of `maps`, each on its own thread, their network passes batched: job `i`
/// recovers map `jobs[i]` by `job(i, passes)`, typically [`Pcm::recover_using`] with
/// `passes`. The results in job order.
pub fn recover_batched<R: Send>(pcm: &Pcm, maps: &[&NetworkMap], jobs: &[usize], job: impl Fn(usize, &PassFn<'_>) -> R + Sync) -> Vec<R> {
    let (inbox, forwards) = std::sync::mpsc::channel::<Forward>();
    let round = Round {
        pcm,
        maps,
        state: Mutex::new(State { live: jobs.len(), ..State::default() }),
        answered: Condvar::new(),
        makers: Permits::new(rayon::current_num_threads()),
        forwards: Mutex::new((!jobs.is_empty()).then_some(inbox)),
    };
    std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .iter()
            .enumerate()
            .map(|(i, &map)| {
                let (round, job) = (&round, &job);
                s.spawn(move || {
                    let _member = Member(round);
                    job(i, &|task: Task, correction: f32, k: &Intrinsics, views: usize| round.pass(map, task, correction, k, views))
                })
            })
            .collect();
        // This thread runs the forwards until the last recovery leaves.
        for (task, rows, views, reply) in forwards {
            let _ = reply.send(pcm.forward_rows(task, &rows, &views));
        }
        handles.into_iter().map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect()
    })
}
