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

Speed: the chroma test runs first on the image sampled every ``stride`` pixels
(a marker of radius >= stride / sqrt(2) always holds a sample), then at full
resolution only inside a box around each colour's samples; all boxes are
classified in one pass, side by side in one "atlas" image. With stride 1 every
pixel is classified once, and the atlas is cut from those labels. Images may be
RGB or RGBA (alpha ignored) and any strides (a view with its rows reversed,
straight from the GL buffer, costs no copy: only samples and boxes are copied).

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

import math
from bisect import bisect_right
from dataclasses import dataclass, field

import cv2
import numpy as np

_NONE = 255  # label of a pixel that is no marker colour
_GAP = 254  # label the atlas looks for between boxes: no pixel has it
_HUE_BINS = 256  # OpenCV's 8-bit full-range hue: bin h is h * 360 / 256 degrees
#: cv2.transform matrix giving (R - G, G - B, B - R), saturated at 0: their maximum is max - min.
_CHANNEL_DIFFERENCES = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 1.0]])
_NEIGHBOURS = np.ones((3, 3), dtype=np.uint8)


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


@dataclass
class _Blob:
    label: int
    centroid: tuple[float, float]
    area: float
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive) in the image
    contacts: dict[int, np.ndarray] = field(default_factory=dict)  # touching label -> edge pixels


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
        if len(self.colours) >= _GAP:
            raise ValueError("MarkerDetector: at most 253 colours")
        self.settings = settings
        self.lookup, self.distinguishable = hue_lookup(self.colours, settings)

    @property
    def num_features(self) -> int:
        return len(self.colours)

    def stride_for(self, width: int) -> int:
        if self.settings.stride is not None:
            return max(1, int(self.settings.stride))
        return max(1, int(width) // 160)

    def detect(self, image: np.ndarray) -> Detection:
        """Centroids (u, v) of each feature's marker in an (H, W, 3) RGB or (H, W, 4) RGBA uint8 image
        (row 0 on top; any strides)."""
        if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
            raise ValueError("MarkerDetector.detect: expected an (H, W, 3) uint8 RGB or (H, W, 4) uint8 RGBA image")
        stride = self.stride_for(image.shape[1])
        pending = self._coarse_boxes(image, stride)
        blobs: list[_Blob] = []
        for _ in range(8):
            if not pending:
                break
            found, pending = self._blobs_in_boxes(image, pending, stride)
            blobs.extend(found)
        return self._assign(blobs, image.shape[1], image.shape[0])

    # -- classification -----------------------------------------------------------
    def _labels(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel: feature label (``_NONE`` if none) and chroma (uint8, max - min channel)."""
        hue, saturation, value = cv2.split(cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL))
        chroma = cv2.multiply(saturation, value, scale=1.0 / 255.0)  # S V / 255 = max - min
        faint = cv2.threshold(chroma, self.settings.min_chroma - 1, 255, cv2.THRESH_BINARY_INV)[1]  # 255: too faint
        return cv2.bitwise_or(cv2.LUT(hue, self.lookup), faint), chroma

    # -- coarse pass: where to look -----------------------------------------------
    def _coarse_boxes(self, image: np.ndarray, stride: int) -> list[tuple[int, list[int]]]:
        """(label, full-resolution box [x0, y0, x1, y1)) around each colour's samples in the coarse image.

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
            return []
        points = points.reshape(-1, 2)
        points[:, 0] //= 3  # (x, y) of the coarse samples with chroma
        if stored is not small:
            points[:, 1] = rows - 1 - points[:, 1]
        found = self._labels(small[points[:, 1], points[:, 0]][:, None, :])[0][:, 0]
        return _label_boxes(found, points, stride, width, height)

    # -- fine pass: centroids -----------------------------------------------------
    def _blobs_in_boxes(self, image: np.ndarray, boxes: list[tuple[int, list[int]]], stride: int):
        """Blobs in all boxes at once: the boxes side by side in one atlas image, one pass over it.

        Returns the blobs of the boxes that no blob reaches the side of, and those
        boxes grown by ``stride`` (to look at again) where one does. Centroids are
        weighted by chroma (coverage); where every member pixel has full chroma
        (no anti-aliasing) that is the plain centroid connected components give.
        """
        atlas, starts, label_row = _atlas(image, boxes)
        labels, chroma = self._labels(atlas)
        member = (labels == label_row).view(np.uint8)
        count, components, stats, centroids = cv2.connectedComponentsWithStats(member, connectivity=8)
        weighted = count > 1 and cv2.minMaxLoc(chroma, mask=member)[0] < 255
        marked = cv2.compare(labels, _NONE, cv2.CMP_NE)
        touching = None
        if count > 1 and cv2.countNonZero(marked) > cv2.countNonZero(member):  # other markers' pixels here
            foreign = cv2.bitwise_and(marked, cv2.compare(member, 0, cv2.CMP_EQ))
            touching = cv2.bitwise_and(cv2.dilate(foreign, _NEIGHBOURS), member)
        height, width = image.shape[:2]
        grown: dict[int, list[int]] = {}
        blobs: dict[int, list[_Blob]] = {}
        for component, ((bx, by, bw, bh, pixels), centroid) in enumerate(zip(stats.tolist(), centroids.tolist())):
            if component == 0:
                continue
            index = bisect_right(starts, bx) - 1
            label, box = boxes[index]
            x0, y0 = box[0] - starts[index], box[1]  # image = atlas + (x0, y0) inside this box
            blob_box = (bx + x0, by + y0, bx + bw + x0, by + bh + y0)
            wider = _grow(box, blob_box, width, height, stride)
            if wider != box:
                grown[index] = _union(grown.get(index, box), wider)
                continue
            if pixels < self.settings.fragment_area:
                continue
            if weighted:
                u, v, mass = _weighted_centroid(components, chroma, component, (bx, by, bw, bh))
            else:
                (u, v), mass = centroid, 255.0 * pixels
            blob = _Blob(label, (u + x0, v + y0), mass / 255.0, blob_box)
            if touching is not None and touching[by : by + bh, bx : bx + bw].any():
                _contacts(blob, components, labels, touching, component, (bx, by, bw, bh), (x0, y0))
            blobs.setdefault(index, []).append(blob)
        found = [blob for index, group in blobs.items() if index not in grown for blob in group]
        again = [(boxes[index][0], box) for index, box in grown.items()]
        return found, again

    # -- which blob is which feature ----------------------------------------------
    def _assign(self, blobs: list[_Blob], width: int, height: int) -> Detection:
        n = self.num_features
        pixels = np.full((n, 2), np.nan)
        area = np.zeros(n)
        status = ["not_seen"] * n
        by_label: dict[int, list[_Blob]] = {}
        for blob in blobs:
            by_label.setdefault(blob.label, []).append(blob)
        for k in range(n):
            found = by_label.get(k, [])
            if not self.distinguishable[k]:
                status[k] = "indistinguishable"
            elif len(found) > 1:
                status[k] = "ambiguous"
            elif found:
                blob = found[0]
                area[k] = blob.area
                status[k] = self._blob_status(blob, by_label, width, height)
                if status[k] == "found":
                    pixels[k] = blob.centroid
        visible = np.array([s == "found" for s in status], dtype=bool)
        return Detection(pixels, visible, area, tuple(status))

    def _blob_status(self, blob: _Blob, by_label: dict[int, list[_Blob]], width: int, height: int) -> str:
        margin = self.settings.border_px
        x0, y0, x1, y1 = blob.box
        if x0 < margin or y0 < margin or x1 > width - margin or y1 > height - margin:
            return "border"
        if blob.area < self.settings.min_area:
            return "too_small"
        for label, edge in blob.contacts.items():
            if label in by_label and self._behind(blob, edge, by_label[label]):
                return "occluded"
        return "found"

    def _behind(self, blob: _Blob, edge: np.ndarray, others: list[_Blob]) -> bool:
        """Whether ``blob`` is the one behind where it touches ``others`` along ``edge``.

        The common edge is the front marker's outline and bows into the one behind. On
        small blobs the bow is below a pixel step (a 4 px marker's edge bows 0.2 px the
        wrong way as often as not): then the smaller blob is behind, as the one in front
        of an equal marker is whole and no farther away.
        """
        bulge = bow(edge, blob.centroid)
        if abs(bulge) > self.settings.bow_px:
            return bulge > 0.0
        return blob.area < max(other.area for other in others)


def _atlas(image: np.ndarray, boxes: list[tuple[int, list[int]]]):
    """The boxes' RGB pixels side by side with one black column between them, the atlas column
    where each box starts, and the label each atlas column looks for (``_GAP`` between boxes)."""
    widths = [box[2] - box[0] for _, box in boxes]
    atlas = np.zeros((max(box[3] - box[1] for _, box in boxes), sum(widths) + len(boxes), 3), dtype=np.uint8)
    starts = []
    x = 0
    for (_, (x0, y0, x1, y1)), w in zip(boxes, widths):
        atlas[: y1 - y0, x : x + w] = image[y0:y1, x0:x1, :3]
        starts.append(x)
        x += w + 1
    runs = [value for label, _ in boxes for value in (label, _GAP)]
    label_row = np.repeat(np.array(runs, dtype=np.uint8), [n for w in widths for n in (w, 1)])[None, :]
    return atlas, starts, label_row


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


def _label_boxes(found: np.ndarray, points: np.ndarray, stride: int, width: int, height: int):
    """(label, full-resolution box) around the samples ``points`` (x, y) of each label in ``found``."""
    order = np.argsort(found, kind="stable")
    found, points = found[order], points[order]
    starts = np.flatnonzero(np.concatenate(([True], found[1:] != found[:-1])))
    lows = np.minimum.reduceat(points, starts, axis=0).tolist()
    highs = np.maximum.reduceat(points, starts, axis=0).tolist()
    boxes = []
    for label, (x0, y0), (x1, y1) in zip(found[starts].tolist(), lows, highs):
        if label != _NONE:
            box = [  # two strides of margin: a blob's rim can slip between the samples
                max(0, (x0 - 2) * stride),
                max(0, (y0 - 2) * stride),
                min(width, (x1 + 3) * stride),
                min(height, (y1 + 3) * stride),
            ]
            boxes.append((label, box))
    return boxes


def _weighted_centroid(components: np.ndarray, chroma: np.ndarray, component: int, box) -> tuple[float, float, float]:
    """Chroma-weighted centroid (atlas coordinates) and chroma mass of one component."""
    bx, by, bw, bh = box
    weights = np.where(components[by : by + bh, bx : bx + bw] == component, chroma[by : by + bh, bx : bx + bw], 0)
    moments = cv2.moments(weights.astype(np.float32))
    return bx + moments["m10"] / moments["m00"], by + moments["m01"] / moments["m00"], moments["m00"]


def _contacts(blob: _Blob, components, labels, touching, component: int, box, offset: tuple[int, int]) -> None:
    """Record, per other marker the blob touches, the blob's pixels along their common edge (image px).

    ``touching`` marks the member pixels next to another marker's: where the blob touches
    one other marker only (the usual case), those are its common edge.
    """
    bx, by, bw, bh = box
    y0, x0 = max(0, by - 1), max(0, bx - 1)
    window = (slice(y0, by + bh + 1), slice(x0, bx + bw + 1))
    mask = (components[window] == component).view(np.uint8)
    around = labels[window]
    others = [o for o in np.unique(around[cv2.dilate(mask, _NEIGHBOURS) > mask]).tolist() if o not in (_NONE, blob.label)]
    for other in others:
        near = touching[window] if len(others) == 1 else cv2.dilate((around == other).view(np.uint8), _NEIGHBOURS)
        contact = cv2.findNonZero(mask & near)
        blob.contacts[int(other)] = contact.reshape(-1, 2) + (x0 + offset[0], y0 + offset[1])


def bow(edge: np.ndarray, centre: tuple[float, float]) -> float:
    """How far (px, mean) the edge points bow from their chord towards the blob's ``centre``.

    Where a marker in front hides part of one behind, their common edge is the
    front marker's convex outline: it bows out of the front blob and into the
    one behind. Positive: the blob at ``centre`` is the one behind. The chord joins
    the edge's two farthest-apart points (the first such pair, row-major).
    """
    count = len(edge)
    if count < 3:
        return 0.0
    x, y = edge[:, 0], edge[:, 1]
    dx, dy = x[:, None] - x, y[:, None] - y
    first, last = divmod(int(np.argmax(dx * dx + dy * dy)), count)
    (fx, fy), (lx, ly) = edge[first].tolist(), edge[last].tolist()
    length = math.hypot(lx - fx, ly - fy)
    nx, ny = (fy - ly) / length, (lx - fx) / length  # unit normal of the chord
    if (centre[0] - fx) * nx + (centre[1] - fy) * ny < 0:
        nx, ny = -nx, -ny
    return float(((x - fx) * nx + (y - fy) * ny).sum()) / count


def _grow(box: list[int], blob: tuple[int, int, int, int], width: int, height: int, stride: int) -> list[int]:
    """``box`` pushed out by ``stride`` on each side that ``blob`` (image coordinates) reaches, inside the image."""
    x0, y0, x1, y1 = box
    return [
        max(0, x0 - stride) if blob[0] == x0 else x0,
        max(0, y0 - stride) if blob[1] == y0 else y0,
        min(width, x1 + stride) if blob[2] == x1 else x1,
        min(height, y1 + stride) if blob[3] == y1 else y1,
    ]


def _union(a: list[int], b: list[int]) -> list[int]:
    return [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
