//! Video features through an `ffmpeg` executable: LeRobot stores camera streams as MP4 files
//! (AV1 by default, H.264 where AV1 decoding is unavailable); [`Ffmpeg`] encodes RGB frames
//! into them and decodes them back, talking to `ffmpeg` over pipes (raw `rgb24` frames), so no
//! codec library is linked into the workspace.
//!
//! The encoder settings are LeRobot's own (`encode_video_frames`): `yuv420p`, a keyframe every
//! 2 frames (`-g 2`, so a frame seeks fast), constant quality (`-crf`, LeRobot's 30 by
//! default: [`LEROBOT_CRF`]), and SVT-AV1's preset 12 for AV1. `yuv420p` halves the chroma
//! resolution and the quantiser rounds, so decoded frames differ from the recorded ones; at
//! quality 30 an encoder may also repeat a frame that barely changed (the export's tests
//! measure both).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use crate::{Error, Result};

/// LeRobot's constant-quality setting (`crf`).
pub const LEROBOT_CRF: u8 = 30;

/// A video codec LeRobot writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum VideoCodec {
    /// AV1 through SVT-AV1 (`libsvtav1`), LeRobot's default.
    #[default]
    Av1,
    /// H.264 through x264 (`libx264`); even frame sizes only.
    H264,
}

impl VideoCodec {
    /// The codec named `av1` or `h264` (any letter case).
    pub fn named(name: &str) -> Result<Self> {
        match name.to_ascii_lowercase().as_str() {
            "av1" | "libsvtav1" => Ok(VideoCodec::Av1),
            "h264" | "libx264" => Ok(VideoCodec::H264),
            other => Err(Error::Invalid(format!(
                "unknown video codec '{other}' (av1 or h264)"
            ))),
        }
    }

    /// The codec's name in `info.json` (`video.codec`).
    pub fn name(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "av1",
            VideoCodec::H264 => "h264",
        }
    }

    /// The ffmpeg encoder.
    pub fn encoder(self) -> &'static str {
        match self {
            VideoCodec::Av1 => "libsvtav1",
            VideoCodec::H264 => "libx264",
        }
    }
}

/// An `ffmpeg` executable.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ffmpeg {
    exe: PathBuf,
}

impl Ffmpeg {
    /// The `ffmpeg` found on `PATH`, or an [`Error::FfmpegNotFound`] saying how to get one.
    pub fn on_path() -> Result<Self> {
        Self::in_search_path(&std::env::var_os("PATH").unwrap_or_default())
    }

    /// The first `ffmpeg` in the directories of a `PATH`-style list.
    pub fn in_search_path(path: &std::ffi::OsStr) -> Result<Self> {
        std::env::split_paths(path)
            .map(|d| d.join("ffmpeg"))
            .find(|p| p.is_file())
            .map(|exe| Ffmpeg { exe })
            .ok_or(Error::FfmpegNotFound)
    }

    /// The executable at `exe` (checked to be a file).
    pub fn at(exe: impl Into<PathBuf>) -> Result<Self> {
        let exe = exe.into();
        if exe.is_file() {
            Ok(Ffmpeg { exe })
        } else {
            Err(Error::Invalid(format!(
                "{}: no ffmpeg executable there",
                exe.display()
            )))
        }
    }

    /// The executable's path.
    pub fn path(&self) -> &Path {
        &self.exe
    }

    fn command(&self) -> Command {
        let mut c = Command::new(&self.exe);
        // SVT-AV1 logs to stderr on its own; 1 = errors only.
        c.env("SVT_LOG", "1")
            .args(["-hide_banner", "-loglevel", "error"]);
        c
    }

    /// Encodes `frames` (each `height × width × 3` RGB bytes) at `fps` into the MP4 file
    /// `out` with LeRobot's settings for `codec` at constant quality `crf` (lower is closer;
    /// [`LEROBOT_CRF`] is LeRobot's).
    pub fn encode<'a>(
        &self,
        out: &Path,
        (height, width): (usize, usize),
        fps: f64,
        (codec, crf): (VideoCodec, u8),
        frames: impl IntoIterator<Item = &'a [u8]>,
    ) -> Result<()> {
        if let Some(p) = out.parent() {
            std::fs::create_dir_all(p).map_err(crate::io(p))?;
        }
        let mut cmd = self.command();
        cmd.args(["-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
            .arg(format!("{width}x{height}"))
            .arg("-framerate")
            .arg(format!("{fps}"))
            .args(["-i", "pipe:0", "-c:v", codec.encoder()])
            .args(["-pix_fmt", "yuv420p", "-g", "2", "-crf"])
            .arg(crf.to_string());
        if codec == VideoCodec::Av1 {
            cmd.args(["-preset", "12"]);
        }
        cmd.args(["-f", "mp4"]).arg(out);
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut child = self.spawn(cmd, out)?;
        let stderr = drain(&mut child);
        let frame_len = height * width * 3;
        let mut written = Ok(());
        if let Some(mut stdin) = child.stdin.take() {
            for (i, f) in frames.into_iter().enumerate() {
                if f.len() != frame_len {
                    written = Err(format!(
                        "frame {i} has {} bytes, {height}×{width} RGB is {frame_len}",
                        f.len()
                    ));
                    break;
                }
                if let Err(e) = stdin.write_all(f) {
                    written = Err(format!("writing frame {i} to ffmpeg: {e}"));
                    break;
                }
            }
        }
        let status = child.wait();
        let said = stderr.join().unwrap_or_default();
        let fail = |message: String| Error::Video {
            path: out.to_path_buf(),
            message,
        };
        match status {
            Ok(s) if s.success() => written.map_err(fail),
            Ok(s) => Err(fail(format!(
                "ffmpeg ({}) exited with {s}: {}{}",
                codec.encoder(),
                said.trim(),
                if said.contains("Unknown encoder") {
                    " (this ffmpeg lacks the encoder; try the other codec)"
                } else {
                    ""
                }
            ))),
            Err(e) => Err(fail(format!("waiting for ffmpeg: {e}"))),
        }
    }

    /// Decodes `frames` frames of `file` starting at the frame shown at `from` seconds, as
    /// contiguous `height × width × 3` RGB bytes. Fewer frames in the file than asked is an
    /// error naming the file.
    pub fn decode(
        &self,
        file: &Path,
        (height, width): (usize, usize),
        fps: f64,
        from: f64,
        frames: usize,
    ) -> Result<Vec<u8>> {
        let fail = |message: String| Error::Video {
            path: file.to_path_buf(),
            message,
        };
        if !file.is_file() {
            return Err(fail("no such video file".into()));
        }
        let mut cmd = self.command();
        // Seek half a frame early: the first frame out is the one shown at `from`.
        let start = from - 0.5 / fps;
        if start > 0.0 {
            cmd.arg("-ss").arg(format!("{start:.6}"));
        }
        cmd.arg("-i")
            .arg(file)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough"])
            .arg("-frames:v")
            .arg(frames.to_string())
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"]);
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = self.spawn(cmd, file)?;
        let stderr = drain(&mut child);
        let mut bytes = Vec::with_capacity(frames * height * width * 3);
        let read = child.stdout.take().map(|mut o| o.read_to_end(&mut bytes));
        let status = child.wait();
        let said = stderr.join().unwrap_or_default();
        match (status, read) {
            (Ok(s), Some(Ok(_))) if s.success() => {}
            (Ok(s), _) => {
                return Err(fail(format!("ffmpeg exited with {s}: {}", said.trim())));
            }
            (Err(e), _) => return Err(fail(format!("waiting for ffmpeg: {e}"))),
        }
        let frame_len = height * width * 3;
        if bytes.len() != frames * frame_len {
            return Err(fail(format!(
                "{} bytes decoded from {from} s, {frames} frames of {height}×{width} RGB are {} \
                 (the video is shorter, or its frames are not {height}×{width})",
                bytes.len(),
                frames * frame_len
            )));
        }
        Ok(bytes)
    }

    fn spawn(&self, mut cmd: Command, file: &Path) -> Result<Child> {
        cmd.spawn().map_err(|e| Error::Video {
            path: file.to_path_buf(),
            message: format!("starting {}: {e}", self.exe.display()),
        })
    }
}

/// Reads the child's stderr on a thread (so a chatty ffmpeg never blocks on a full pipe).
fn drain(child: &mut Child) -> std::thread::JoinHandle<String> {
    let err = child.stderr.take();
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut e) = err {
            let _ = e.read_to_string(&mut s);
        }
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codecs_are_named_in_any_case() {
        assert_eq!(VideoCodec::named("AV1").unwrap(), VideoCodec::Av1);
        assert_eq!(VideoCodec::named("libx264").unwrap(), VideoCodec::H264);
        let e = VideoCodec::named("vp9").unwrap_err().to_string();
        assert!(e.contains("'vp9'") && e.contains("av1 or h264"), "{e}");
        assert_eq!(VideoCodec::H264.name(), "h264");
    }

    #[test]
    fn ffmpeg_is_looked_for_in_each_directory() {
        let dir = std::env::temp_dir().join(format!("nestdex-ffmpeg-{}", std::process::id()));
        let bin = dir.join("b");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::write(bin.join("ffmpeg"), b"").unwrap();
        let list = std::env::join_paths([dir.join("a"), bin.clone()]).unwrap();
        assert_eq!(
            Ffmpeg::in_search_path(&list).unwrap().path(),
            bin.join("ffmpeg")
        );
        let none = std::env::join_paths([dir.join("a")]).unwrap();
        let e = Ffmpeg::in_search_path(&none).unwrap_err().to_string();
        assert!(e.contains("ffmpeg") && e.contains("PATH"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_executable_is_named() {
        let e = Ffmpeg::at("/nonexistent/ffmpeg").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/ffmpeg"), "{e}");
    }
}
