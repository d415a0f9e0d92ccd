//! Frames of a video file picked by timestamp, decoded through the ffmpeg
//! libraries (libavformat, libavcodec, libswscale), the way LeRobot reads its
//! video features: seek to the key frame at or before the first wanted time,
//! decode forward in presentation order, and give each wanted time the
//! decoded frame closest to it, refusing one further away than the
//! tolerance. Any codec the libraries decode is read (AV1 through dav1d,
//! H.264, HEVC, ...); frames come out as RGB24.

use std::path::Path;
use std::sync::Once;

use ffmpeg::format::Pixel;
use ffmpeg::media::Type;
use ffmpeg::software::scaling;
use ffmpeg::util::frame::Video as VideoFrame;
use ffmpeg_next as ffmpeg;
use ndarray::Array4;

pub mod encode;

/// LeRobot's default `tolerance_s`: a decoded frame answers a wanted time
/// only when their presentation times differ by at most this many seconds.
pub const LEROBOT_TOLERANCE_S: f64 = 1e-4;

/// Why frames could not be read.
#[derive(Debug, Clone, PartialEq)]
pub enum VideoError {
    /// The file does not open or decode as a video (its text says why).
    Unreadable(String),
    /// No decoded frame lies within the tolerance of wanted time number
    /// `query` (an index into the times asked for); `nearest` is the
    /// presentation time of the closest frame decoded, if any was.
    NoFrameAt {
        /// Index of the wanted time.
        query: usize,
        /// The closest decoded frame's time, in seconds.
        nearest: Option<f64>,
    },
}

fn unreadable(what: &str, e: ffmpeg::Error) -> VideoError {
    VideoError::Unreadable(format!("{what}: {e}"))
}

/// Initialises the libraries once and silences their own logging: errors
/// reach the user as gsr's one-line messages instead.
fn init() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // Registration is a no-op on FFmpeg >= 4, and cannot fail there.
        let _ = ffmpeg::init();
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Quiet);
    });
}

/// The best frame found so far for one wanted time.
struct Pick {
    time: f64,
    /// Distance of the closest decoded frame, and its time.
    nearest: Option<(f64, f64)>,
    /// RGB bytes (`H x W x 3`) of the closest frame within the tolerance.
    pixels: Option<Vec<u8>>,
}

/// Converts decoded frames to packed RGB24, rebuilding the converter when
/// the frame format changes.
struct ToRgb {
    scaler: Option<(scaling::Context, Pixel, u32, u32)>,
    rgb: VideoFrame,
}

impl ToRgb {
    fn new() -> Self {
        Self {
            scaler: None,
            rgb: VideoFrame::empty(),
        }
    }

    fn convert(&mut self, frame: &VideoFrame) -> Result<(Vec<u8>, u32, u32), VideoError> {
        let (format, w, h) = (frame.format(), frame.width(), frame.height());
        if !matches!(&self.scaler, Some((_, f, sw, sh)) if (*f, *sw, *sh) == (format, w, h)) {
            let context =
                scaling::Context::get(format, w, h, Pixel::RGB24, w, h, scaling::Flags::BILINEAR)
                    .map_err(|e| unreadable(&format!("no RGB conversion from {format:?}"), e))?;
            self.scaler = Some((context, format, w, h));
        }
        let (scaler, ..) = self.scaler.as_mut().expect("set above");
        scaler
            .run(frame, &mut self.rgb)
            .map_err(|e| unreadable("converting a frame to RGB", e))?;
        let stride = self.rgb.stride(0);
        let row = w as usize * 3;
        let data = self.rgb.data(0);
        let mut out = Vec::with_capacity(row * h as usize);
        for y in 0..h as usize {
            out.extend_from_slice(&data[y * stride..y * stride + row]);
        }
        Ok((out, w, h))
    }
}

/// Decodes the frames of `path`'s best video stream at presentation times
/// `times` (seconds, any order) as `times.len() x H x W x 3` RGB, each the
/// decoded frame closest to its time, which must lie within `tolerance_s`
/// of it. Decoding starts at the key frame at or before the earliest time
/// and stops after the latest.
pub fn frames_at(path: &Path, times: &[f64], tolerance_s: f64) -> Result<Array4<u8>, VideoError> {
    init();
    let mut input = ffmpeg::format::input(&path).map_err(|e| unreadable("opening", e))?;
    let stream = input
        .streams()
        .best(Type::Video)
        .ok_or_else(|| VideoError::Unreadable("the file has no video stream".into()))?;
    let index = stream.index();
    let time_base = f64::from(stream.time_base());
    let context = ffmpeg::codec::context::Context::from_parameters(stream.parameters())
        .map_err(|e| unreadable("reading the stream's codec parameters", e))?;
    let mut decoder = context
        .decoder()
        .video()
        .map_err(|e| unreadable("opening the stream's decoder", e))?;

    let mut picks: Vec<Pick> = times
        .iter()
        .map(|&time| Pick {
            time,
            nearest: None,
            pixels: None,
        })
        .collect();
    if times.is_empty() {
        return Ok(Array4::zeros((0, 0, 0, 3)));
    }
    let (first, last) = times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &t| {
            (lo.min(t), hi.max(t))
        });
    let start = first - tolerance_s;
    if start > 0.0 {
        // Microseconds (AV_TIME_BASE); the key frame at or before `start`.
        let target = (start * 1e6).floor() as i64 - 1;
        input
            .seek(target, ..target)
            .map_err(|e| unreadable("seeking", e))?;
    }

    let mut to_rgb = ToRgb::new();
    let mut size: Option<(u32, u32)> = None;
    let mut frame = VideoFrame::empty();
    let mut done = false;
    let mut take = |frame: &VideoFrame, picks: &mut [Pick]| -> Result<bool, VideoError> {
        let Some(pts) = frame.timestamp() else {
            return Ok(false);
        };
        let at = pts as f64 * time_base;
        let mut rgb: Option<Vec<u8>> = None;
        for pick in picks.iter_mut() {
            let distance = (at - pick.time).abs();
            if pick.nearest.is_none_or(|(d, _)| distance < d) {
                pick.nearest = Some((distance, at));
                if distance <= tolerance_s {
                    if rgb.is_none() {
                        let (bytes, w, h) = to_rgb.convert(frame)?;
                        let (first_w, first_h) = *size.get_or_insert((w, h));
                        if (first_w, first_h) != (w, h) {
                            return Err(VideoError::Unreadable(format!(
                                "frames change size within the video ({w} x {h} after {first_w} x {first_h})"
                            )));
                        }
                        rgb = Some(bytes);
                    }
                    pick.pixels.clone_from(&rgb);
                }
            }
        }
        Ok(at > last + tolerance_s)
    };
    let mut packet = ffmpeg::Packet::empty();
    while !done {
        match packet.read(&mut input) {
            Ok(()) => {}
            Err(ffmpeg::Error::Eof) => break,
            Err(e) => return Err(unreadable("reading a packet", e)),
        }
        if packet.stream() != index {
            continue;
        }
        decoder
            .send_packet(&packet)
            .map_err(|e| unreadable("decoding", e))?;
        while !done && decoder.receive_frame(&mut frame).is_ok() {
            done = take(&frame, &mut picks)?;
        }
    }
    if !done {
        // Frames still held by the decoder (reordering, frame threads).
        decoder
            .send_eof()
            .map_err(|e| unreadable("flushing the decoder", e))?;
        while !done && decoder.receive_frame(&mut frame).is_ok() {
            done = take(&frame, &mut picks)?;
        }
    }

    let (w, h) = size.unwrap_or((0, 0));
    let mut out = Array4::<u8>::zeros((picks.len(), h as usize, w as usize, 3));
    for (query, pick) in picks.into_iter().enumerate() {
        let Some(pixels) = pick.pixels else {
            return Err(VideoError::NoFrameAt {
                query,
                nearest: pick.nearest.map(|(_, at)| at),
            });
        };
        out.index_axis_mut(ndarray::Axis(0), query)
            .as_slice_mut()
            .expect("a standard-layout row")
            .copy_from_slice(&pixels);
    }
    Ok(out)
}
