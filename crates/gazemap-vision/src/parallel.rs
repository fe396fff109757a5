//! Offline input with frames in parallel across cores: the frames of a recording are cut into
//! contiguous segments, each segment runs through one worker's [`HeadPosePipeline`] in order
//! (tracking inside the segment; a segment starts with a whole-frame search), and the results
//! come back in frame order. Image files are decoded by the workers, so decoding is parallel
//! too.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

use crate::VisionError;
use crate::detect::TagDetector;
use crate::image::{GrayImage, read_image};
use crate::input::SourceFrame;
use crate::pipeline::{FrameResult, HeadPosePipeline};

/// A frame waiting to be processed: its image, or the file to read it from.
#[derive(Debug)]
pub enum FrameInput {
    /// Decoded already (a y4m stream), or why it could not be.
    Image(Result<GrayImage, VisionError>),
    /// An image file, decoded by the worker that processes it.
    File(PathBuf),
}

/// A frame of a recording in the queue: 0-based index, a name for messages, its input.
#[derive(Debug)]
pub struct QueuedFrame {
    /// 0-based frame index.
    pub index: u64,
    /// The file, or `stdin:frame N`.
    pub name: String,
    /// The image or its file.
    pub input: FrameInput,
}

impl From<SourceFrame> for QueuedFrame {
    fn from(f: SourceFrame) -> Self {
        Self {
            index: f.index,
            name: f.name,
            input: FrameInput::Image(f.image),
        }
    }
}

/// One processed frame: index, name, and the pipeline's result (or why the frame could not
/// be read or processed).
pub type ProcessedFrame = (u64, String, Result<FrameResult, VisionError>);

/// Runs `frames` through `workers` pipelines made by `make` (one per worker thread: the C
/// detector is not `Send`), in segments of `segment` consecutive frames, and hands every
/// result to `sink` in frame order as soon as the segments before it are done. At most
/// `2 × workers` segments are in flight, so a stream is not read far ahead.
///
/// With one worker and a segment longer than the recording this is the sequential pipeline;
/// with more, each segment's first frame is searched whole (its pipeline is reset), so the
/// results differ from the sequential run only in where those frames looked.
///
/// # Errors
///
/// The first error of `make` (the pipeline could not be set up).
pub fn process_in_segments<D, M>(
    frames: impl Iterator<Item = QueuedFrame>,
    workers: usize,
    segment: usize,
    make: M,
    mut sink: impl FnMut(ProcessedFrame),
) -> Result<(), VisionError>
where
    D: TagDetector,
    M: Fn() -> Result<HeadPosePipeline<D>, VisionError> + Sync,
{
    let workers = workers.max(1);
    let segment = segment.max(1);
    let (job_tx, job_rx) = mpsc::sync_channel::<(usize, Vec<QueuedFrame>)>(workers);
    let job_rx = Arc::new(Mutex::new(job_rx));
    let (done_tx, done_rx) = mpsc::channel::<(usize, Result<Vec<ProcessedFrame>, VisionError>)>();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let job_rx = Arc::clone(&job_rx);
            let done_tx = done_tx.clone();
            let make = &make;
            scope.spawn(move || {
                let mut pipeline = match make() {
                    Ok(p) => Some(p),
                    Err(e) => {
                        let _ = done_tx.send((usize::MAX, Err(e)));
                        None
                    }
                };
                loop {
                    let job = job_rx.lock().expect("no worker panics").recv();
                    let Ok((id, frames)) = job else { break };
                    let Some(p) = pipeline.as_mut() else {
                        // A worker without a pipeline hands its segments back unprocessed.
                        let _ = done_tx.send((
                            id,
                            Err(VisionError::Detector {
                                reason: "the pipeline of a worker could not be set up".into(),
                            }),
                        ));
                        continue;
                    };
                    p.reset();
                    let out = frames
                        .into_iter()
                        .map(|f| {
                            let image = match f.input {
                                FrameInput::Image(i) => i,
                                FrameInput::File(path) => read_image(&path),
                            };
                            let result = image.and_then(|image| p.process(f.index, &image));
                            (f.index, f.name, result)
                        })
                        .collect();
                    if done_tx.send((id, Ok(out))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(done_tx);
        let mut pending: BTreeMap<usize, Vec<ProcessedFrame>> = BTreeMap::new();
        let mut next_out = 0usize;
        let mut in_flight = 0usize;
        let mut first_error = None;
        let mut handle = |(id, r): (usize, Result<Vec<ProcessedFrame>, VisionError>),
                          pending: &mut BTreeMap<usize, Vec<ProcessedFrame>>,
                          next_out: &mut usize,
                          sink: &mut dyn FnMut(ProcessedFrame)| {
            match r {
                Ok(v) => {
                    pending.insert(id, v);
                }
                Err(e) => {
                    if first_error.is_none() {
                        first_error = Some(e);
                    }
                    pending.insert(id, Vec::new());
                }
            }
            while let Some(v) = pending.remove(next_out) {
                for f in v {
                    sink(f);
                }
                *next_out += 1;
            }
        };
        let mut frames = frames.peekable();
        let mut id = 0usize;
        while frames.peek().is_some() {
            let seg: Vec<QueuedFrame> = frames.by_ref().take(segment).collect();
            // Back-pressure: wait for a result when 2 × workers segments are out.
            while in_flight >= 2 * workers {
                match done_rx.recv() {
                    Ok(msg) => {
                        if msg.0 != usize::MAX {
                            in_flight -= 1;
                        }
                        handle(msg, &mut pending, &mut next_out, &mut sink);
                    }
                    Err(_) => break,
                }
            }
            if job_tx.send((id, seg)).is_err() {
                break;
            }
            id += 1;
            in_flight += 1;
            while let Ok(msg) = done_rx.try_recv() {
                if msg.0 != usize::MAX {
                    in_flight -= 1;
                }
                handle(msg, &mut pending, &mut next_out, &mut sink);
            }
        }
        drop(job_tx);
        for msg in done_rx.iter() {
            handle(msg, &mut pending, &mut next_out, &mut sink);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    })
}
