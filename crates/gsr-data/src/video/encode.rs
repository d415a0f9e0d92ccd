//! Frames written as an mp4 video through the ffmpeg libraries, with the
//! settings LeRobot's recorder uses (`yuv420p`, a key frame every 2 frames
//! so a training loader's random reads decode little, constant quality 30,
//! SVT-AV1 at its fastest preset) and no reordered frames: frame `k` is
//! shown at `k / fps` seconds, the time [`super::frames_at`] and LeRobot's
//! readers look it up by.

use std::path::Path;

use ffmpeg::format::Pixel;
use ffmpeg::software::scaling;
use ffmpeg::util::frame::Video as VideoFrame;
use ffmpeg::{Dictionary, Rational};
use ffmpeg_next as ffmpeg;
use ndarray::ArrayView3;

use super::init;

/// Why a video could not be written (the text says what and why).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoWriteError(pub String);

impl std::fmt::Display for VideoWriteError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for VideoWriteError {}

fn failed(what: &str, e: ffmpeg::Error) -> VideoWriteError {
    VideoWriteError(format!("{what}: {e}"))
}

/// The codecs LeRobot writes its video features with, as gsr can write them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoCodec {
    /// AV1 through SVT-AV1 (`libsvtav1`): LeRobot's default. SVT-AV1 1.x
    /// takes frames of at least 64 x 64 pixels.
    Av1,
    /// H.264 through x264 (`libx264`): decoded everywhere, any even size.
    H264,
}

impl VideoCodec {
    /// The codec's name as `info.json`'s `video.codec` gives it (what
    /// PyAV's `codec.canonical_name` says of the stream).
    pub fn name(self) -> &'static str {
        match self {
            Self::Av1 => "av1",
            Self::H264 => "h264",
        }
    }

    /// The ffmpeg encoder that writes it.
    pub fn encoder(self) -> &'static str {
        match self {
            Self::Av1 => "libsvtav1",
            Self::H264 => "libx264",
        }
    }

    /// The encoder's private options: LeRobot's `crf` 30 for both, and
    /// SVT-AV1's preset 12 (its fastest).
    fn options(self) -> Dictionary<'static> {
        let mut options = Dictionary::new();
        options.set("crf", "30");
        if self == Self::Av1 {
            options.set("preset", "12");
        }
        options
    }
}

/// A key frame every this many frames (LeRobot's `g`).
const GOP: u32 = 2;

/// The pixel format written: 4:2:0 chroma, which every decoder reads and
/// which needs even frame sizes.
const PIXEL_FORMAT: Pixel = Pixel::YUV420P;

/// `info.json`'s `video.pix_fmt` of what [`write_mp4`] writes.
pub const PIXEL_FORMAT_NAME: &str = "yuv420p";

/// Writes `frames` (each `H x W x 3` RGB, all one size) to a new mp4 file
/// `path` in `codec` at `fps` frames per second; returns how many frames
/// were written. Frame sizes must be even (4:2:0 chroma); a size or
/// encoder the linked libraries refuse is an error saying which.
pub fn write_mp4<'a>(
    path: &Path,
    codec: VideoCodec,
    fps: u32,
    frames: impl IntoIterator<Item = ArrayView3<'a, u8>>,
) -> Result<usize, VideoWriteError> {
    init();
    let mut frames = frames.into_iter().peekable();
    let Some(first) = frames.peek() else {
        return Err(VideoWriteError("no frames to write".into()));
    };
    let (h, w, c) = first.dim();
    if c != 3 {
        return Err(VideoWriteError(format!(
            "frames have {c} channels; a video is written from RGB (3)"
        )));
    }
    if h % 2 == 1 || w % 2 == 1 || h == 0 || w == 0 {
        return Err(VideoWriteError(format!(
            "frames are {w} x {h} pixels; {PIXEL_FORMAT_NAME} video needs even, non-zero sizes"
        )));
    }
    let mut writer = Mp4Writer::create(path, codec, fps, w as u32, h as u32)?;
    let mut written = 0;
    for frame in frames {
        if frame.dim() != (h, w, 3) {
            return Err(VideoWriteError(format!(
                "frame {written} is {:?}, frame 0 {:?} (H x W x C)",
                frame.dim(),
                (h, w, 3)
            )));
        }
        writer.push(frame)?;
        written += 1;
    }
    writer.finish()?;
    Ok(written)
}

/// An open mp4 file with one video stream, fed RGB frames in order.
struct Mp4Writer {
    output: ffmpeg::format::context::Output,
    encoder: ffmpeg::encoder::Video,
    to_yuv: scaling::Context,
    rgb: VideoFrame,
    yuv: VideoFrame,
    frame_rate: Rational,
    stream_time_base: Rational,
    next_pts: i64,
}

impl Mp4Writer {
    fn create(
        path: &Path,
        codec: VideoCodec,
        fps: u32,
        width: u32,
        height: u32,
    ) -> Result<Self, VideoWriteError> {
        let name = codec.encoder();
        let found = ffmpeg::encoder::find_by_name(name).ok_or_else(|| {
            VideoWriteError(format!(
                "the linked ffmpeg libraries have no {name} encoder (for {} video)",
                codec.name()
            ))
        })?;
        let mut output =
            ffmpeg::format::output(&path).map_err(|e| failed("creating the file", e))?;
        let global_header = output
            .format()
            .flags()
            .contains(ffmpeg::format::Flags::GLOBAL_HEADER);
        let frame_rate = Rational(fps as i32, 1);
        let mut setup = ffmpeg::codec::context::Context::new_with_codec(found)
            .encoder()
            .video()
            .map_err(|e| failed(&format!("setting up {name}"), e))?;
        setup.set_width(width);
        setup.set_height(height);
        setup.set_format(PIXEL_FORMAT);
        setup.set_time_base(frame_rate.invert());
        setup.set_frame_rate(Some(frame_rate));
        setup.set_gop(GOP);
        // No reordered (B-) frames: each frame decodes from the key frame at
        // or before it, where a reader seeking by time starts (LeRobot's
        // PyAV reader loses frames that reference one before that key frame).
        setup.set_max_b_frames(0);
        if global_header {
            setup.set_flags(ffmpeg::codec::Flags::GLOBAL_HEADER);
        }
        let encoder = setup.open_with(codec.options()).map_err(|e| {
            let limits = match codec {
                VideoCodec::Av1 => {
                    " (SVT-AV1 1.x takes frames of at least 64 x 64; H.264 any even size)"
                }
                VideoCodec::H264 => "",
            };
            VideoWriteError(format!(
                "{name} refused {width} x {height} frames at {fps} fps: {e}{limits}"
            ))
        })?;
        let mut stream = output
            .add_stream(found)
            .map_err(|e| failed("adding the video stream", e))?;
        stream.set_parameters(&encoder);
        stream.set_time_base(frame_rate.invert());
        output
            .write_header()
            .map_err(|e| failed("writing the mp4 header", e))?;
        // The muxer may pick its own time base for the stream.
        let stream_time_base = output.stream(0).expect("added above").time_base();
        let to_yuv = scaling::Context::get(
            Pixel::RGB24,
            width,
            height,
            PIXEL_FORMAT,
            width,
            height,
            scaling::Flags::BILINEAR,
        )
        .map_err(|e| failed("no RGB to YUV conversion", e))?;
        Ok(Self {
            output,
            encoder,
            to_yuv,
            rgb: VideoFrame::new(Pixel::RGB24, width, height),
            yuv: VideoFrame::empty(),
            frame_rate,
            stream_time_base,
            next_pts: 0,
        })
    }

    /// Encodes one `H x W x 3` frame, shown at `next_pts / fps`.
    fn push(&mut self, frame: ArrayView3<u8>) -> Result<(), VideoWriteError> {
        let (h, w, _) = frame.dim();
        let stride = self.rgb.stride(0);
        let pixels = frame.as_standard_layout();
        let rows = pixels.as_slice().expect("standard layout");
        let data = self.rgb.data_mut(0);
        for (y, row) in rows.chunks_exact(w * 3).enumerate().take(h) {
            data[y * stride..y * stride + w * 3].copy_from_slice(row);
        }
        self.to_yuv
            .run(&self.rgb, &mut self.yuv)
            .map_err(|e| failed("converting a frame to YUV", e))?;
        self.yuv.set_pts(Some(self.next_pts));
        self.next_pts += 1;
        self.encoder
            .send_frame(&self.yuv)
            .map_err(|e| failed("encoding a frame", e))?;
        self.write_packets()
    }

    /// Moves every packet the encoder has ready into the file.
    fn write_packets(&mut self) -> Result<(), VideoWriteError> {
        let mut packet = ffmpeg::Packet::empty();
        while self.encoder.receive_packet(&mut packet).is_ok() {
            packet.set_stream(0);
            // Each frame lasts one frame time; the muxer's edit list ends
            // at the last packet's end, so without it the last frame is
            // cut off where the encoder leaves durations unset (x264).
            if packet.duration() == 0 {
                packet.set_duration(1);
            }
            packet.rescale_ts(self.frame_rate.invert(), self.stream_time_base);
            packet
                .write_interleaved(&mut self.output)
                .map_err(|e| failed("writing a packet", e))?;
        }
        Ok(())
    }

    /// Flushes the encoder and closes the file.
    fn finish(mut self) -> Result<(), VideoWriteError> {
        self.encoder
            .send_eof()
            .map_err(|e| failed("flushing the encoder", e))?;
        self.write_packets()?;
        self.output
            .write_trailer()
            .map_err(|e| failed("writing the mp4 index", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::video::{LEROBOT_TOLERANCE_S, frames_at};
    use ndarray::Array4;

    /// Smooth frames that move: frame `k` is a gradient shifted by `k`.
    fn clip(n: usize, side: usize) -> Array4<u8> {
        Array4::from_shape_fn((n, side, side, 3), |(k, y, x, c)| {
            ((x * 3 + y * 2 + k * 5 + c * 40) % 200 + 20) as u8
        })
    }

    fn round_trip(codec: VideoCodec) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        let frames = clip(12, 64);
        let written = write_mp4(&path, codec, 10, frames.outer_iter()).unwrap();
        assert_eq!(written, 12);
        let times: Vec<f64> = (0..12).map(|k| k as f64 / 10.0).collect();
        let back = frames_at(&path, &times, LEROBOT_TOLERANCE_S).unwrap();
        assert_eq!(back.shape(), frames.shape());
        // Lossy, but each frame is its own: closer to itself than to its
        // neighbours.
        let error = |a: usize, b: usize| -> f64 {
            let (x, y) = (
                back.index_axis(ndarray::Axis(0), a),
                frames.index_axis(ndarray::Axis(0), b),
            );
            x.iter()
                .zip(y.iter())
                .map(|(&p, &q)| (f64::from(p) - f64::from(q)).abs())
                .sum::<f64>()
                / x.len() as f64
        };
        for k in 0..12 {
            assert!(
                error(k, k) < 12.0,
                "{codec:?} frame {k}: mean error {}",
                error(k, k)
            );
            for other in [k.wrapping_sub(1), k + 1] {
                if other < 12 {
                    assert!(
                        error(k, k) < error(k, other),
                        "{codec:?} frame {k} vs {other}"
                    );
                }
            }
        }
    }

    #[test]
    fn h264_frames_read_back_at_their_times() {
        round_trip(VideoCodec::H264);
    }

    #[test]
    fn av1_frames_read_back_at_their_times() {
        round_trip(VideoCodec::Av1);
    }

    #[test]
    fn sizes_the_encoder_cannot_take_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.mp4");
        let odd = Array4::<u8>::zeros((2, 63, 64, 3));
        let err = write_mp4(&path, VideoCodec::H264, 10, odd.outer_iter()).unwrap_err();
        assert!(format!("{err:?}").contains("64 x 63"), "{err:?}");
        let gray = Array4::<u8>::zeros((2, 64, 64, 1));
        let err = write_mp4(&path, VideoCodec::H264, 10, gray.outer_iter()).unwrap_err();
        assert!(format!("{err:?}").contains("1 channels"), "{err:?}");
        let small = Array4::<u8>::zeros((2, 16, 16, 3));
        let err = write_mp4(&path, VideoCodec::Av1, 10, small.outer_iter()).unwrap_err();
        assert!(
            format!("{err:?}").contains("libsvtav1 refused 16 x 16"),
            "{err:?}"
        );
        let none = Array4::<u8>::zeros((0, 16, 16, 3));
        assert!(write_mp4(&path, VideoCodec::H264, 10, none.outer_iter()).is_err());
    }
}
