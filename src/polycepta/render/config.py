"""How results are drawn and written (:class:`RenderConfig`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RenderConfig:
    """How results are drawn and written.

    Attributes:
        thickness: box line thickness, output pixels.
        font_scale: OpenCV Hershey font scale of the id tags and the caption (0.5 ~ 12 px high).
        text_thickness: stroke width of the text, pixels.
        trail_length: how many frames of centre history to draw as a fading line behind each
            visible id (the current frame included); 0 or 1 draws no trail.
        trail_thickness: trail line width, pixels.
        max_width: frames wider than this are downscaled (aspect kept) before drawing; None
            keeps the full size. 960 halves 1920-wide MOT17/20 frames.
        fps: output frame rate; None uses the frame source's rate (e.g. seqinfo.ini frameRate).
        show_score: add the score to each id tag ("7 0.93").
        show_frame: add the frame number to the caption.
        gif_max_bytes: size budget of a GIF; frames are downscaled (down to gif_min_width), then
            subsampled in time, to fit it. 5 MB keeps a GIF easy to attach or embed.
        gif_min_width: a GIF is never downscaled below this width to meet the budget.
        jpeg_quality: quality of the JPEG frames of a folder output (OpenCV's 0..100).
    """

    thickness: int = 2
    font_scale: float = 0.5
    text_thickness: int = 1
    trail_length: int = 20
    trail_thickness: int = 2
    max_width: int | None = 960
    fps: float | None = None
    show_score: bool = False
    show_frame: bool = True
    gif_max_bytes: int = 5_000_000
    gif_min_width: int = 320
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        for name in ("thickness", "text_thickness", "trail_thickness", "gif_max_bytes"):
            if getattr(self, name) < 1:
                raise ValueError(f"RenderConfig.{name} must be >= 1")
        if self.font_scale <= 0:
            raise ValueError("RenderConfig.font_scale must be > 0")
        if self.trail_length < 0:
            raise ValueError("RenderConfig.trail_length must be >= 0")
        if self.max_width is not None and self.max_width < 16:
            raise ValueError("RenderConfig.max_width must be >= 16 (or None)")
        if self.gif_min_width < 16:
            raise ValueError("RenderConfig.gif_min_width must be >= 16")
        if self.fps is not None and not self.fps > 0:
            raise ValueError("RenderConfig.fps must be > 0 (or None)")
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError("RenderConfig.jpeg_quality must lie in 0..100")
