"""Segment one object photographed in front of a black curtain: fast, classical, checked.

Why classical: the study's hand-view photos show one object on a black curtain, so the
object is simply "everything clearly brighter than the curtain". A learned model would
be slower, need weights, and fail in ways that are harder to see. What is needed is
speed (a dataset build segments every photo) and an honest report, so that a bad mask
is flagged for review instead of silently poisoning the training set.

How (about 2-4 ms for a 1600x1200 photo on one core):

1. Work at reduced resolution (longest side ~400 px): subsample, blur, and take the
   brightest channel (a saturated blue object is dark in grey but bright in blue).
2. Threshold: Otsu first, then move the threshold down to midway between the curtain
   and the object's *darkest* pixels. Otsu alone lands in the middle of a bright
   object's shading and cuts off its darker rims; the midpoint between curtain and rim
   is where an edge pixel is half covered.
3. Open and close (removes specks, bridges hairline gaps), keep the largest connected
   component, and fill holes smaller than ``max_hole_fraction`` of the object (dark
   logos, specular dropouts) while keeping large ones (the opening of a mug handle is
   background, not object).
4. Refine the edge at full resolution, only in a band two coarse pixels wide around
   the coarse boundary, so the mask is exact to the pixel where it matters.

The :class:`SegmentReport` says how much of the frame the mask covers, whether it
touches the border (object cut off), whether several large blobs were found (two
objects, a hand, a shadow), and the object/curtain contrast. Any failed check sets
``flagged`` and adds a plain-language reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class SegmentConfig:
    """Segmentation settings; the defaults suit 1600x1200 photos on a black curtain."""

    work_side: int = 400  # longest side of the reduced-resolution working image
    blur_ksize: int = 5  # Gaussian blur at working resolution (odd; 0 or 1 = none)
    threshold: float | None = None  # fixed threshold (0-255) instead of the automatic one
    rim_fraction: float = 0.4  # threshold = curtain + this x (object's dark rim - curtain)
    rim_quantile: float = 0.02  # the object's 'dark rim' level: this quantile of its pixels
    morph_px: int = 3  # opening/closing kernel at working resolution (0 = none)
    max_hole_fraction: float = 0.02  # fill holes smaller than this fraction of the object
    refine: bool = True  # refine the boundary at full resolution
    # Quality checks (a failed check flags the mask for review).
    min_area_fraction: float = 0.002
    max_area_fraction: float = 0.6
    large_component_ratio: float = 0.15  # a blob this size vs the largest counts as "large"
    min_contrast_sd: float = 5.0  # object-curtain separation, in curtain standard deviations
    min_intensity_gap: float = 20.0  # object median minus curtain median, grey levels
    max_background_level: float = 60.0  # curtain median above this: not a dark background


@dataclass
class SegmentReport:
    """Quality of one mask. ``flagged`` masks must be reviewed, not used blindly."""

    area_fraction: float
    touches_border: bool
    n_large_components: int
    contrast: float  # (object mean - curtain mean) / curtain sd at working resolution
    intensity_gap: float  # object median - curtain median, grey levels
    threshold: float  # the threshold used (0-255, brightest-channel intensity)
    flagged: bool = False
    reasons: list[str] = field(default_factory=list)
    source: str = "auto"  # "auto" (just segmented), "cache" (read back) or "override"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SegmentReport:
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class SegmentResult:
    mask: np.ndarray  # bool HxW, True on the object
    report: SegmentReport


_TRIPLET = np.ones((1, 3), np.uint8)


def _brightest_channel(img: np.ndarray) -> np.ndarray:
    """max(B, G, R) per pixel, as a contiguous HxW uint8 image.

    For a 3-channel image with contiguous rows, a 1x3 dilation of the rows seen as
    B,G,R,B,G,R,... puts each pixel's channel maximum on its G byte: ~3x faster than
    split + two max passes.
    """
    if img.ndim == 2:
        return img
    if img.shape[2] == 1:
        return np.ascontiguousarray(img[..., 0])
    if img.shape[2] == 3 and img.strides[2] == 1 and img.strides[1] == 3:
        d = cv2.dilate(img.reshape(img.shape[0], -1), _TRIPLET)
        return np.ascontiguousarray(d[:, 1::3])
    b, g, r = cv2.split(np.ascontiguousarray(img[..., :3]))
    return cv2.max(cv2.max(b, g), r)


def _hist_stats(hist: np.ndarray) -> tuple[float, float, float, float]:
    """(count, mean, sd, median) of a 256-bin histogram."""
    n = float(hist.sum())
    if n <= 0:
        return 0.0, 0.0, 0.0, 0.0
    levels = np.arange(256, dtype=np.float64)
    mean = float((hist * levels).sum() / n)
    sd = float(np.sqrt(max((hist * (levels - mean) ** 2).sum() / n, 0.0)))
    med = float(np.searchsorted(np.cumsum(hist), n / 2))
    return n, mean, sd, med


def _percentile(hist: np.ndarray, q: float) -> float:
    c = np.cumsum(hist)
    return float(np.searchsorted(c, q * c[-1])) if c[-1] > 0 else 0.0


def _hist(g: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    return cv2.calcHist([g], [0], mask, [256], [0, 256]).ravel().astype(np.float64)


def _auto_threshold(g: np.ndarray, hist: np.ndarray, cfg: SegmentConfig) -> float:
    t_otsu, _ = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    ti = int(t_otsu)
    bg, fg = hist.copy(), hist.copy()
    bg[ti + 1 :] = 0
    fg[: ti + 1] = 0
    if fg.sum() == 0 or bg.sum() == 0:
        return float(t_otsu)
    bg_med = _percentile(bg, 0.5)
    bg_hi = _percentile(bg, 0.995)
    fg_rim = _percentile(fg, cfg.rim_quantile)  # the object's darkest pixels (its rims)
    t = bg_med + cfg.rim_fraction * (fg_rim - bg_med)
    # Never below the curtain's bright tail (that would grow noise), never above Otsu.
    return float(min(max(t, bg_hi + 1.0), t_otsu))


def _curtain_level(hist: np.ndarray) -> tuple[float, float]:
    """(mode, one-sided sd) of the curtain: the histogram's peak and its dark flank.

    Robust to any number of objects, since the curtain fills most of the frame and
    objects are brighter; the bright flank is not used because objects sit there.
    """
    mode = int(np.argmax(hist))
    below = np.cumsum(hist[: mode + 1])
    lo = float(np.searchsorted(below, 0.317 * below[-1]))  # P(X < mode - sd | X < mode)
    return float(mode), max(float(mode) - lo, 1.0)


def _large_blobs_near_curtain(
    g: np.ndarray, hist: np.ndarray, main_area: float, t: float, cfg: SegmentConfig
) -> int:
    """Large blobs found with a threshold just above the curtain (0 if that is ``t``).

    The main threshold adapts to the object; a second, darker object (a black mug next
    to a yellow ball) falls below it and would go unnoticed. A threshold just above the
    curtain finds it, so the photo is flagged. "Large" is relative to the main object.
    """
    mode, sd = _curtain_level(hist)
    t_low = mode + max(8.0 * sd, 0.5 * cfg.min_intensity_gap)
    if t_low >= t:
        return 0
    _, b = cv2.threshold(g, t_low, 255, cv2.THRESH_BINARY)
    if cfg.morph_px and cfg.morph_px > 1:
        b = cv2.morphologyEx(b, cv2.MORPH_OPEN, np.ones((cfg.morph_px, cfg.morph_px), np.uint8))
    n, _, stats, _ = cv2.connectedComponentsWithStats(b, connectivity=8)
    return int((stats[1:, cv2.CC_STAT_AREA] >= cfg.large_component_ratio * main_area).sum())


def _fill_small_holes(comp: np.ndarray, max_hole_px: float) -> np.ndarray:
    """Fill background regions enclosed by ``comp`` (uint8 0/255) smaller than a size.

    Holes are the inner contours of a two-level contour tree (cheap on a small image).
    """
    contours, hier = cv2.findContours(comp, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hier is None:
        return comp
    holes = [c for c, hh in zip(contours, hier[0], strict=True)
             if hh[3] >= 0 and cv2.contourArea(c) <= max_hole_px]
    if not holes:
        return comp
    out = comp.copy()
    cv2.drawContours(out, holes, -1, 255, thickness=cv2.FILLED)
    return out


def segment(image_bgr: np.ndarray, config: SegmentConfig | None = None) -> SegmentResult:
    """Segment the one object in ``image_bgr`` (HxWx3 uint8) from its dark background."""
    cfg = config or SegmentConfig()
    img = np.asarray(image_bgr)
    if img.ndim not in (2, 3) or img.size == 0 or img.dtype != np.uint8:
        raise ValueError(
            f"segment() needs an HxWx3 uint8 BGR image, got shape {img.shape} dtype {img.dtype}"
        )
    h, w = img.shape[:2]
    f = max(1, int(round(max(h, w) / max(cfg.work_side, 16))))
    sw, sh = max(w // f, 1), max(h // f, 1)
    small = img if f == 1 else cv2.resize(img, (sw, sh), interpolation=cv2.INTER_NEAREST)
    g = _brightest_channel(small)
    if cfg.blur_ksize and cfg.blur_ksize > 1:
        k = cfg.blur_ksize | 1
        g = cv2.GaussianBlur(g, (k, k), 0)
    all_hist = _hist(g)
    t = float(cfg.threshold) if cfg.threshold is not None else _auto_threshold(g, all_hist, cfg)
    _, b = cv2.threshold(g, t, 255, cv2.THRESH_BINARY)
    if cfg.morph_px and cfg.morph_px > 1:
        kern = np.ones((cfg.morph_px, cfg.morph_px), np.uint8)
        b = cv2.morphologyEx(b, cv2.MORPH_OPEN, kern)
        b = cv2.morphologyEx(b, cv2.MORPH_CLOSE, kern)

    n, lab, stats, _ = cv2.connectedComponentsWithStats(b, connectivity=8)
    mask = np.zeros((h, w), dtype=bool)
    reasons: list[str] = []
    if n < 2:
        report = SegmentReport(0.0, False, 0, 0.0, 0.0, t, True,
                               ["no object found: nothing is brighter than the background"])
        return SegmentResult(mask, report)
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = int(np.argmax(areas)) + 1
    n_large = int((areas >= cfg.large_component_ratio * areas.max()).sum())

    # Work inside the component's bounding box (+ a margin for the refinement band).
    x, y, bw, bh = (int(v) for v in stats[best, :4])
    x0, y0 = max(x - 2, 0), max(y - 2, 0)
    x1, y1 = min(x + bw + 2, sw), min(y + bh + 2, sh)
    comp = np.where(lab[y0:y1, x0:x1] == best, np.uint8(255), np.uint8(0))
    comp = _fill_small_holes(comp, cfg.max_hole_fraction * float(areas[best - 1]))
    n_large = max(n_large, _large_blobs_near_curtain(g, all_hist, float(areas[best - 1]), t, cfg))

    # Contrast from working-resolution histograms: object vs curtain.
    fg_hist = _hist(np.ascontiguousarray(g[y0:y1, x0:x1]), comp)
    bg_hist = all_hist - fg_hist
    _, fg_mean, _, fg_med = _hist_stats(fg_hist)
    _, bg_mean, bg_sd, bg_med = _hist_stats(bg_hist)
    contrast = (fg_mean - bg_mean) / max(bg_sd, 1.0)
    gap = fg_med - bg_med

    # Full resolution: coarse interior as is, boundary band re-thresholded per pixel.
    X0, Y0 = x0 * f, y0 * f
    X1 = w if x1 == sw else x1 * f
    Y1 = h if y1 == sh else y1 * f
    rw, rh = X1 - X0, Y1 - Y0
    up = cv2.resize(comp, (rw, rh), interpolation=cv2.INTER_NEAREST)
    if cfg.refine and f > 1:
        kern3 = np.ones((3, 3), np.uint8)
        band = cv2.bitwise_xor(cv2.dilate(comp, kern3), cv2.erode(comp, kern3))
        band_up = cv2.resize(band, (rw, rh), interpolation=cv2.INTER_NEAREST)
        fine = cv2.blur(_brightest_channel(img[Y0:Y1, X0:X1]), (3, 3))
        _, fine = cv2.threshold(fine, t, 255, cv2.THRESH_BINARY)
        up = np.where(band_up > 0, fine, up)
    roi_mask = up > 0
    mask[Y0:Y1, X0:X1] = roi_mask

    area_fraction = float(np.count_nonzero(roi_mask)) / float(h * w)
    touches = bool(
        (Y0 == 0 and roi_mask[0].any())
        or (Y1 == h and roi_mask[-1].any())
        or (X0 == 0 and roi_mask[:, 0].any())
        or (X1 == w and roi_mask[:, -1].any())
    )
    if area_fraction < cfg.min_area_fraction:
        reasons.append(
            f"mask covers {area_fraction:.2%} of the frame (< {cfg.min_area_fraction:.2%}): "
            "object missing, too far, or too dark"
        )
    if area_fraction > cfg.max_area_fraction:
        reasons.append(
            f"mask covers {area_fraction:.1%} of the frame (> {cfg.max_area_fraction:.0%}): "
            "background not dark, or object too close"
        )
    if bg_med > cfg.max_background_level:
        reasons.append(
            f"background is not dark (median {bg_med:.0f} > {cfg.max_background_level:.0f}): "
            "segmentation assumes a black curtain; check the mask"
        )
    if touches:
        reasons.append("mask touches the image border: the object may be cut off")
    if n_large >= 2:
        reasons.append(
            f"{n_large} large blobs found: another object, a hand or a reflection is in view"
        )
    if contrast < cfg.min_contrast_sd or gap < cfg.min_intensity_gap:
        reasons.append(
            f"low contrast: object is {gap:.0f} grey levels ({contrast:.1f} sd) above the "
            f"background (need {cfg.min_intensity_gap:.0f} and {cfg.min_contrast_sd:.0f} sd)"
        )
    report = SegmentReport(
        area_fraction=area_fraction,
        touches_border=touches,
        n_large_components=n_large,
        contrast=float(contrast),
        intensity_gap=float(gap),
        threshold=float(t),
        flagged=bool(reasons),
        reasons=reasons,
    )
    return SegmentResult(mask, report)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b)) / union


def baseline_otsu(image_bgr: np.ndarray) -> np.ndarray:
    """Reference: full-resolution grey Otsu + morphology + largest component + holes.

    The straightforward pipeline the fast :func:`segment` is benchmarked against.
    """
    g = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    g = cv2.GaussianBlur(g, (5, 5), 0)
    _, b = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    kern = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    b = cv2.morphologyEx(b, cv2.MORPH_OPEN, kern)
    b = cv2.morphologyEx(b, cv2.MORPH_CLOSE, kern)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(b, connectivity=8)
    if n < 2:
        return np.zeros(g.shape, bool)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    comp = np.where(lab == best, np.uint8(255), np.uint8(0))
    ff = comp.copy()
    pad = np.zeros((g.shape[0] + 2, g.shape[1] + 2), np.uint8)
    cv2.floodFill(ff, pad, (0, 0), 255)
    return (comp > 0) | (ff == 0)


def describe_mask(
    image_bgr: np.ndarray, mask: np.ndarray, config: SegmentConfig | None = None
) -> SegmentReport:
    """A quality report for a mask made elsewhere (a hand-made override), not flagged.

    The numbers are measured the same way as for :func:`segment`, so a reviewer sees how
    the hand-made mask compares; it is trusted (``flagged=False``) because a person made it.
    """
    cfg = config or SegmentConfig()
    m = np.asarray(mask, bool)
    h, w = m.shape
    f = max(1, int(round(max(h, w) / max(cfg.work_side, 16))))
    g = _brightest_channel(np.asarray(image_bgr)[::f, ::f])
    ms = m[::f, ::f]
    fg = np.bincount(g[ms].ravel(), minlength=256).astype(np.float64)
    bg = np.bincount(g[~ms].ravel(), minlength=256).astype(np.float64)
    _, fg_mean, _, fg_med = _hist_stats(fg)
    _, bg_mean, bg_sd, bg_med = _hist_stats(bg)
    n, _, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    n_large = int((areas >= cfg.large_component_ratio * areas.max()).sum()) if n > 1 else 0
    touches = bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
    return SegmentReport(
        area_fraction=float(np.count_nonzero(m)) / float(h * w),
        touches_border=touches,
        n_large_components=n_large,
        contrast=float((fg_mean - bg_mean) / max(bg_sd, 1.0)),
        intensity_gap=float(fg_med - bg_med),
        threshold=-1.0,  # none: the mask was not thresholded
        flagged=False,
        reasons=[],
        source="override",
    )


def object_box(rgb: np.ndarray, config: SegmentConfig | None = None) -> tuple[tuple[int, int, int, int] | None, str]:
    """``(box, why)``: the box (pascal_voc, max exclusive) of the one object in an RGB picture
    taken as the study takes hand-view photos (on a black curtain), for a model that takes the
    object's square (``graspkit train --crop box``); ``None`` and the reasons where the mask is
    empty or flagged (no curtain, two objects, the object cut off)."""
    res = segment(np.ascontiguousarray(np.asarray(rgb)[..., ::-1]), config)
    ys, xs = np.nonzero(res.mask)
    if xs.size == 0:
        return None, "no object found (nothing brighter than the background)"
    if res.report.flagged:
        return None, "; ".join(res.report.reasons)
    return (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1), ""
