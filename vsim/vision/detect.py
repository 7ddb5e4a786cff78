"""Coloured marker detection: each feature's sub-pixel centroid and label, from the image alone.

Every feature of a target is a flat-coloured, emissive marker of a known colour
(``Target.colours``). A pixel belongs to marker k when its chroma (max - min
channel) is high and its hue is that of colour k; the body (grey) and the
background (black) have almost no chroma. Hue and chroma survive blending with
grey, white or black, so anti-aliased edge pixels keep their label, and their
chroma is the marker's coverage of the pixel: the centroid is weighted by it.

Lighting changes a marker's colour: MuJoCo multiplies it by emission + ambient
+ diffuse (``light_gain``, 1.45 to 2.64 in vsim's scene: measured by rendering
a grey marker) and clips at 255, so a channel strictly between 0 and 255
brightens with the light: (255, 128, 0) renders anywhere from (255, 185, 0) to
(255, 255, 0). Each colour therefore owns a hue *interval*; colours whose
intervals overlap cannot be told apart, and their features are always reported
missing ('indistinguishable') rather than guessed.

Classifying a pixel is one table lookup: the label of every 24-bit colour is
worked out once per palette (OpenCV's HSV conversion of all 2^24 colours once a
process, ~0.3 s, then the rule above, ~0.05 s a palette) and read at the
pixel's RGB bytes taken as one little-endian number (every platform MuJoCo runs
on); its chroma likewise, from one table shared by all palettes. These are the
labels OpenCV's conversion gives, without its ~35 us a call.

Speed: the chroma test runs first on the image sampled every ``stride`` pixels
(a marker of radius >= stride / sqrt(2) always holds a sample), then at full
resolution only inside a box around each colour's samples. All boxes are
measured, grown where a blob reaches a box's side, and their blobs turned into
each feature's status and centroid in one compiled call
(:func:`vsim.vision._kernels.measure_windows`, numba): labels, 8-connected blobs,
their sums, their pixels next to other markers and the bows of those edges.
Images may be RGB or RGBA (alpha ignored) and any strides (a view with its rows
reversed, straight from the GL buffer, costs no copy).

Tracking (:class:`MarkerTracker`): in a servo loop the markers move a few
pixels between frames, so the coarse pass can be skipped. Each feature is looked
for in a window around its blob in the previous frame, moved by the blob's last
displacement (constant velocity) and widened by a margin; a window whose blob
reaches its side grows until the blob is whole, so a tracked blob is the blob a
full search finds. The full search runs when there is nothing to track from
(first frame, after ``reset``), when a feature had no blob in the previous frame
(it may have come into view anywhere), or when a window holds no blob of its
colour (the marker moved farther than predicted, or left): missing features are
never reported from a window alone. (A second blob of a colour far from the
first one, which a full search reports 'ambiguous', is not looked for while
tracking; each colour marks one feature of one target.)

A feature is missing (NaN pixel, visible False) when it is

* 'not_seen': no blob of its colour;
* 'too_small': its blob has fewer than ``min_area`` pixels;
* 'border': its blob comes within ``border_px`` of the image border (cut off);
* 'ambiguous': two separate blobs of its colour;
* 'occluded': its blob touches another marker's blob and their common edge
  bows into it (by more than ``bow_px``; that edge is the outline of the marker
  in front, convex; the one behind has a bite out of it and a biased centroid),
  or, where the edge bows less than ``bow_px`` either way (pixel steps then
  swamp the shape), its blob is the smaller of the two;
* 'indistinguishable': its colour cannot be told from another one under the
  scene's lighting (see above).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

_NONE = 255  # label of a pixel that is no marker colour
_HUE_BINS = 256  # OpenCV's 8-bit full-range hue: bin h is h * 360 / 256 degrees
#: cv2.transform matrix giving (R - G, G - B, B - R), saturated at 0: their maximum is max - min.
_CHANNEL_DIFFERENCES = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 1.0]])
_RGB_BITS = 0x00FFFFFF  # the R, G, B bytes of a pixel read as a little-endian 32-bit word
_COLOURS = 1 << 24


@dataclass(frozen=True)
class DetectorSettings:
    """Thresholds of :class:`MarkerDetector` (pixel counts at full resolution)."""

    min_chroma: int = 50  # max - min channel (0-255) of a marker pixel
    min_area: int = 12  # smaller blobs: 'too_small'
    fragment_area: int = 3  # smaller blobs are ignored (neither found nor ambiguous)
    hue_tolerance_deg: float = 7.0  # beyond each colour's hue interval
    light_gain: tuple[float, float] = (1.4, 2.7)  # what the scene's lights multiply marker colours by
    stride: int | None = None  # coarse pass step; None: image width // 160, at least 1
    border_px: int = 1
    bow_px: float = 0.5  # a touching blob whose common edge bows into it by more is 'occluded'; less
    # either way is pixel steps, and the smaller of the two blobs is 'occluded'


@dataclass(frozen=True)
class Detection:
    """Per feature: centroid pixel (NaN when missing), whether found, blob area (px) and why not."""

    pixels: np.ndarray  # (N, 2) float
    visible: np.ndarray  # (N,) bool
    area: np.ndarray  # (N,) float, chroma-weighted pixel count (0 when not seen)
    status: tuple[str, ...]  # 'found' or why not (see the module docstring)
    boxes: np.ndarray | None = None  # (N, 4) int: x0, y0, x1, y1 (exclusive) around the feature's blobs; -1: none


def _hue_deg(rgb: np.ndarray) -> np.ndarray:
    """OpenCV's hue (degrees, 8-bit full range) of uint8 RGB rows: exactly what the detector sees."""
    hsv = cv2.cvtColor(np.asarray(rgb, dtype=np.uint8).reshape(-1, 1, 3), cv2.COLOR_RGB2HSV_FULL)
    return hsv[:, 0, 0].astype(float) * 360.0 / _HUE_BINS


def hue_interval(colour: np.ndarray, light_gain: tuple[float, float]) -> tuple[float, float]:
    """(centre, half-width) in degrees of the hues ``colour`` takes when lit by any gain in the range."""
    gains = np.linspace(light_gain[0], light_gain[1], 65)[:, None]
    rendered = np.round(np.clip(np.asarray(colour, dtype=float)[None, :] * gains, 0.0, 255.0))
    hues = _hue_deg(rendered)
    reference = hues[len(hues) // 2]
    offsets = (hues - reference + 180.0) % 360.0 - 180.0
    lo, hi = offsets.min(), offsets.max()
    return float((reference + 0.5 * (lo + hi)) % 360.0), float(0.5 * (hi - lo))


@lru_cache(maxsize=1)
def _colour_cube() -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's 8-bit full-range hue and the chroma (S V / 255 = max - min) of every 24-bit colour,
    indexed by the colour's RGB bytes read as a little-endian word (~0.3 s, once a process)."""
    if sys.byteorder != "little":
        raise RuntimeError("vsim.vision.detect reads pixels as little-endian words")
    words = np.arange(_COLOURS, dtype=np.uint32).reshape(4096, 4096)
    hsv = cv2.cvtColor(cv2.cvtColor(words.view(np.uint8).reshape(4096, 4096, 4), cv2.COLOR_RGBA2RGB), cv2.COLOR_RGB2HSV_FULL)
    hue, saturation, value = cv2.split(hsv)
    chroma = cv2.multiply(saturation, value, scale=1.0 / 255.0)
    for table in (hue, chroma):
        table.flags.writeable = False
    return hue.ravel(), chroma.ravel()


def chroma_table() -> np.ndarray:
    """The chroma (max - min channel) of every 24-bit colour, indexed by its little-endian RGB word."""
    return _colour_cube()[1]


@lru_cache(maxsize=8)
def _label_table(hue_labels: bytes, min_chroma: int) -> np.ndarray:
    """The feature label of every 24-bit colour (``_NONE`` if none): its hue bin's label where its
    chroma reaches ``min_chroma``."""
    hue, chroma = _colour_cube()
    table = cv2.LUT(hue, np.frombuffer(hue_labels, dtype=np.uint8)).ravel()
    table[chroma < min_chroma] = _NONE
    table.flags.writeable = False
    return table


def rgb_words(pixels: np.ndarray) -> np.ndarray:
    """The table index (little-endian RGB word) of each pixel of a (..., 3) or (..., 4) uint8 array."""
    if pixels.shape[-1] == 4 and pixels.strides[-1] == 1 and pixels.strides[-2] == 4:
        return pixels.view(np.uint32)[..., 0] & _RGB_BITS
    rgb = pixels[..., :3].astype(np.uint32)
    return rgb[..., 0] | (rgb[..., 1] << 8) | (rgb[..., 2] << 16)


def hue_lookup(colours: np.ndarray, settings: DetectorSettings) -> tuple[np.ndarray, np.ndarray]:
    """The label of each 8-bit hue bin (``_NONE`` if none) and which colours are distinguishable."""
    bins = np.arange(_HUE_BINS) * 360.0 / _HUE_BINS
    slack = settings.hue_tolerance_deg + 0.5 * 360.0 / _HUE_BINS
    members = np.zeros((len(colours), _HUE_BINS), dtype=bool)
    for k, colour in enumerate(colours):
        centre, half_width = hue_interval(colour, settings.light_gain)
        distance = np.abs((bins - centre + 180.0) % 360.0 - 180.0)
        members[k] = distance <= half_width + slack
    shared = members.sum(axis=0) > 1
    distinguishable = ~np.any(members & shared[None, :], axis=1)
    lookup = np.full(_HUE_BINS, _NONE, dtype=np.uint8)
    for k in np.flatnonzero(distinguishable):
        lookup[members[k]] = k
    return lookup, distinguishable


class MarkerDetector:
    """Finds the markers of the given colours (one per feature, in feature order) in RGB images."""

    def __init__(self, colours: np.ndarray, settings: DetectorSettings = DetectorSettings()):
        self.colours = np.asarray(colours, dtype=np.uint8).reshape(-1, 3)
        if len(self.colours) >= _NONE:
            raise ValueError("MarkerDetector: at most 254 colours")
        self.settings = settings
        self.lookup, self.distinguishable = hue_lookup(self.colours, settings)
        self._label_of = _label_table(self.lookup.tobytes(), int(settings.min_chroma))
        self._chroma_of = chroma_table()
        self._limits = np.array([settings.fragment_area, settings.min_area, settings.border_px, settings.bow_px], dtype=float)

    @property
    def num_features(self) -> int:
        return len(self.colours)

    def stride_for(self, width: int) -> int:
        if self.settings.stride is not None:
            return max(1, int(self.settings.stride))
        return max(1, int(width) // 160)

    def detect(self, image: np.ndarray) -> Detection:
        """Centroids (u, v) of each feature's marker in an (H, W, 3) RGB or (H, W, 4) RGBA uint8 image
        (row 0 on top; any strides), from a search of the whole image."""
        _check_image(image)
        stride = self.stride_for(image.shape[1])
        windows, labels = self._coarse_boxes(image, stride)
        kernels = compiled()
        *found, _ = kernels.measure_windows(
            kernels.packed_words(image), windows, labels, stride, self._label_of, self._chroma_of, _NONE,
            self.distinguishable, self._limits,
        )
        return self._detection(*found)

    def detect_near(self, image: np.ndarray, boxes: np.ndarray, before: np.ndarray, wanted: np.ndarray) -> Detection | None:
        """The detection from a window per feature ``wanted`` ((K,) int64) around its blob's box in the
        previous frame (``boxes`` (N, 4) int64, x0 < 0: none) moved by its displacement from the frame
        before (``before``, likewise) (:func:`vsim.vision._kernels.predicted_windows`), windows whose
        blob reaches a side grown until it is whole; labels without a window reported 'not_seen'. None
        when a wanted feature had no blob, its window left the image, or a window holds no blob of its
        label (then only a full search can tell what became of that feature). One compiled call."""
        _check_image(image)
        kernels = compiled()
        *found, settled = kernels.measure_tracked(
            kernels.packed_words(image), boxes, before, wanted, self._label_of, self._chroma_of, _NONE,
            self.distinguishable, self._limits,
        )
        return self._detection(*found) if settled else None

    @staticmethod
    def _detection(pixels, area, boxes, codes, visible) -> Detection:
        """The Detection of the compiled loops' results (status codes named)."""
        names = compiled().STATUS_NAMES
        return Detection(pixels, visible, area, tuple([names[code] for code in codes.tolist()]), boxes)

    # -- classification -----------------------------------------------------------
    def labels(self, pixels: np.ndarray) -> np.ndarray:
        """Per pixel of a (..., 3) RGB or (..., 4) RGBA uint8 array: its feature label (``_NONE`` if none)."""
        return self._label_of[rgb_words(pixels)]

    # -- coarse pass: where to look -----------------------------------------------
    def _coarse_boxes(self, image: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution boxes ((K, 4) int64 x0, y0, x1, y1, exclusive) around each colour's samples in
        the coarse image, and their labels ((K,) int64).

        Chroma is tested on every sample at once: the saturated differences
        (R - G, G - B, B - R) hold max - min in one of their channels. Hue is
        computed only for the few samples that pass. (Samples with their rows
        reversed are tested as stored, and the rows of what passes counted back.)
        """
        height, width = image.shape[:2]
        small = sample(image, stride)
        rows, cols = small.shape[:2]
        stored = small[::-1] if small.strides[0] < 0 else small
        differences = cv2.transform(stored, _CHANNEL_DIFFERENCES).reshape(rows, cols * 3)
        points = cv2.findNonZero(cv2.compare(differences, self.settings.min_chroma, cv2.CMP_GE))
        if points is None:
            return np.empty((0, 4), dtype=np.int64), np.empty(0, dtype=np.int64)
        points = points.reshape(-1, 2)
        points[:, 0] //= 3  # (x, y) of the coarse samples with chroma
        if stored is not small:
            points[:, 1] = rows - 1 - points[:, 1]
        found = self.labels(small[points[:, 1], points[:, 0]])
        return _label_boxes(found, points, stride, width, height)


class MarkerTracker:
    """Detection frame to frame: each marker looked for near where it was (see the module docstring).

    Gives the detections a full search would give, at a fraction of its cost
    while every feature stays in view. ``searches`` and ``frames`` count the full
    searches and all detections, for benchmarks. Call :meth:`reset` between
    unrelated image sequences (it only saves time: a wrong guess costs a search).
    """

    def __init__(self, detector: MarkerDetector):
        self.detector = detector
        self.searches = 0
        self.frames = 0
        self._wanted = np.flatnonzero(detector.distinguishable).astype(np.int64)
        self._unknown = np.full((detector.num_features, 4), -1, dtype=np.int64)  # boxes of no blob
        self._last: Detection | None = None
        self._before: Detection | None = None

    def reset(self) -> None:
        self._last = self._before = None

    def detect(self, image: np.ndarray) -> Detection:
        detection = None
        if self._last is not None and self._last.boxes is not None:
            before = self._before.boxes if self._before is not None and self._before.boxes is not None else self._unknown
            detection = self.detector.detect_near(image, self._last.boxes, before, self._wanted)
        if detection is None:
            detection = self.detector.detect(image)
            self.searches += 1
        self.frames += 1
        self._before, self._last = self._last, detection
        return detection


@lru_cache(maxsize=1)
def compiled():
    """:mod:`vsim.vision._kernels`, the vision layer's compiled loops, imported on first use (it loads
    numba, ~0.5 s, which ``import vsim`` and the analytic sensor do without)."""
    from vsim.vision import _kernels

    return _kernels


def _check_image(image: np.ndarray) -> None:
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise ValueError("MarkerDetector.detect: expected an (H, W, 3) uint8 RGB or (H, W, 4) uint8 RGBA image")


def sample(image: np.ndarray, stride: int) -> np.ndarray:
    """The pixels of an RGB or RGBA image (any strides) at every ``stride``-th row and column from
    (0, 0), as (H // stride, W // stride, 3) RGB (what a nearest-neighbour resize keeps): contiguous,
    or at stride 1 of an image with its rows reversed, a row-reversed view of a contiguous array."""
    rows, cols = image.shape[0] // stride, image.shape[1] // stride
    if stride == 1:
        if image.strides[0] < 0:
            return sample(image[::-1], 1)[::-1]
        return cv2.cvtColor(_cv_ready(image), cv2.COLOR_RGBA2RGB) if image.shape[2] == 4 else _cv_ready(image)
    if image.shape[2] == 4 and image.strides[1:] == (4, 1):  # one 32-bit word a pixel: numpy picks them fast
        words = image.view(np.uint32)[: rows * stride : stride, : cols * stride : stride]
        return cv2.cvtColor(np.ascontiguousarray(words).view(np.uint8).reshape(rows, cols, 4), cv2.COLOR_RGBA2RGB)
    small = cv2.resize(_cv_ready(image[: rows * stride, : cols * stride]), (cols, rows), interpolation=cv2.INTER_NEAREST)
    return cv2.cvtColor(small, cv2.COLOR_RGBA2RGB) if image.shape[2] == 4 else small


def _cv_ready(image: np.ndarray) -> np.ndarray:
    """``image`` as OpenCV takes it without copying (rows at positive steps, pixels packed), copied if not."""
    if image.strides[0] > 0 and image.strides[1:] == (image.shape[2], 1):
        return image
    return np.ascontiguousarray(image)


def _label_boxes(found: np.ndarray, points: np.ndarray, stride: int, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution boxes ((K, 4) int64) around the samples ``points`` (x, y) of each label in
    ``found`` (but ``_NONE``), in label order, and those labels ((K,) int64)."""
    order = np.argsort(found, kind="stable")
    found, points = found[order], points[order]
    starts = np.flatnonzero(np.concatenate(([True], found[1:] != found[:-1])))
    lows = np.minimum.reduceat(points, starts, axis=0).tolist()
    highs = np.maximum.reduceat(points, starts, axis=0).tolist()
    boxes, labels = [], []
    for label, (x0, y0), (x1, y1) in zip(found[starts].tolist(), lows, highs):
        if label != _NONE:
            boxes.append([  # two strides of margin: a blob's rim can slip between the samples
                max(0, (x0 - 2) * stride),
                max(0, (y0 - 2) * stride),
                min(width, (x1 + 3) * stride),
                min(height, (y1 + 3) * stride),
            ])
            labels.append(label)
    return np.array(boxes, dtype=np.int64).reshape(-1, 4), np.array(labels, dtype=np.int64)


def bow(edge: np.ndarray, centre: tuple[float, float]) -> float:
    """How far (px, mean) the edge points (n, 2) bow from their chord towards the blob's ``centre``.

    Where a marker in front hides part of one behind, their common edge is the
    front marker's convex outline: it bows out of the front blob and into the
    one behind. Positive: the blob at ``centre`` is the one behind. The chord joins
    the edge's two farthest-apart points (the first such pair, row-major). The
    detector measures all edges of a frame at once (``_kernels.contact_bows``);
    this is the same for one edge.
    """
    points = np.asarray(edge, dtype=np.int64).reshape(-1, 2)
    contacts = np.zeros((len(points), 4), dtype=np.int64)
    contacts[:, 1:3] = points
    result = compiled().contact_bows(contacts, np.array([centre], dtype=float))
    return float(result[0, 2]) if len(result) else 0.0
