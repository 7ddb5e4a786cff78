"""Compiled inner loops of the vision layer: marker blobs and the sphere's silhouette in windows.

:func:`scan_windows` does, per window, in one pass over its pixels, what a chain
of small OpenCV and numpy calls did before (each ~5-10 us on a small image, tens
of them per frame): look each pixel's label up in the colour table, find the
8-connected blobs of the window's own label, add up their pixel counts,
coordinates and chroma-weighted coordinates, and list the blob pixels next to
pixels of another marker colour (the common edges the occlusion test reads).
Pixels outside a window count as no marker, as if the window were cut out of
the image on black. :func:`silhouette_scan` does the same for the marked
sphere's bright silhouette: its bounding box and its sub-pixel edge points.

A tracked frame is one call each for the markers and for the sphere, Python
only naming the results: :func:`measure_tracked` (windows predicted from the
last boxes, :func:`predicted_windows`; blobs, window growth and each feature's
status, :func:`measure_windows`, which a full search calls too) and
:func:`tracked_circle` (silhouette window, outline and circle fit,
:func:`fit_ray_circle`). Each Python-level call and numpy operation costs
microseconds, more so in a render loop that evicts the caches between frames.

Writing fast numba here: an array variable reassigned inside a loop (grown by
doubling) makes numba count references on every pass, so arrays only grow
outside per-pixel loops; helpers called per row or per run are inlined
(``inline="always"``: a call passing arrays counts references too); sums of
integer pixel coordinates are exact in float64, so blobs may be added up run
by run instead of pixel by pixel with the same results.

Compiled with numba on first use and cached on disk (``cache=True``); imported
lazily so that ``import vsim`` does not load numba.
"""
from __future__ import annotations

import cv2
import numba
import numpy as np

from vsim.vision.detect import _RGB_BITS as RGB_BITS  # R, G, B of a little-endian RGBA word

#: Columns of the per-blob statistics :func:`scan_windows` returns.
WINDOW, X0, Y0, X1, Y1, PIXELS, SUM_X, SUM_Y, CHROMA, CHROMA_X, CHROMA_Y = range(11)
STATS = 11


@numba.njit(cache=True, nogil=True)
def scan_windows(words, windows, window_labels, label_table, chroma_table, none_label):  # pragma: no cover (compiled)
    """Blobs of each window's label in an image given as (H, W) 32-bit words (little-endian RGBA,
    any row stride: see :func:`packed_words`).

    ``windows``: (K, 4) int64 x0, y0, x1, y1 (exclusive, inside the image);
    ``window_labels``: (K,) the label each window looks for. Returns

    * stats (B, STATS) float64, one row per blob, windows in order and blobs in
      the raster order of their first pixel: window index, image box x0, y0, x1,
      y1 (exclusive), pixel count, sums of x and y, chroma sum and chroma-weighted
      sums of x and y (image coordinates of pixel centres at integers);
    * contacts (T, 4) int64: blob row, x, y of each blob pixel next (8-neighbourhood,
      inside the window) to a pixel of another marker label, once per such label,
      in raster order within each window;
    * the smallest chroma of any blob pixel (255 when there is none).

    Blobs are found as runs of the label along rows joined where they touch
    (:func:`_label_runs`), their sums added up in integers (exact, so the same
    whatever the order the pixels are visited in); output arrays only grow outside
    the per-pixel loops (an array reassigned in a loop costs reference counting on
    every pass).
    """
    largest = 1
    for k in range(windows.shape[0]):
        largest = max(largest, (windows[k, 2] - windows[k, 0]) * (windows[k, 3] - windows[k, 1]))
    labels = np.empty(largest, dtype=np.uint8)
    foreign = np.empty(largest, dtype=np.bool_)  # per window row: whether it holds another marker's pixel
    stats = np.empty((16, STATS))  # grown by doubling: large arrays made per call cost page faults
    contacts = np.empty((64, 4), dtype=np.int64)
    runs = np.empty((64, RUN_COLUMNS), dtype=np.int64)
    seen = np.empty(8, dtype=np.int64)
    blobs = 0
    touching = 0
    least_chroma = 255
    for k in range(windows.shape[0]):
        x0, y0, x1, y1 = windows[k, 0], windows[k, 1], windows[k, 2], windows[k, 3]
        width, height = x1 - x0, y1 - y0
        own = window_labels[k]
        _window_labels(words, x0, y0, width, height, own, label_table, none_label, labels, foreign)
        while runs.shape[0] < (width // 2 + 1) * height:
            runs = _doubled(runs)
        count = _label_runs(labels, width, height, own, runs)
        if count == 0:
            continue
        found = _root_runs(runs, count)
        while blobs + found > stats.shape[0]:
            stats = _doubled(stats)
        least_chroma = min(least_chroma, _run_stats(runs, count, found, words, chroma_table, x0, y0, k, blobs, stats))
        for run in range(count):  # runs in raster order: so are their contacts
            y = runs[run, RUN_Y]
            if not (foreign[y] or (y > 0 and foreign[y - 1]) or (y + 1 < height and foreign[y + 1])):
                continue
            while touching + 8 * (runs[run, RUN_END] - runs[run, RUN_START]) > contacts.shape[0]:
                contacts = _doubled(contacts)
            touching = _run_contacts(labels, width, height, own, none_label, runs[run], blobs, x0, y0, contacts, touching, seen)
        blobs += found
    return stats[:blobs], contacts[:touching], least_chroma


#: Columns of the runs :func:`_label_runs` finds: row, first x, last x + 1, parent run (union-find), blob.
RUN_Y, RUN_START, RUN_END, RUN_PARENT, RUN_BLOB = range(5)
RUN_COLUMNS = 5


@numba.njit(cache=True, nogil=True)
def _window_labels(words, x0, y0, width, height, own, label_table, none_label, labels, foreign):  # pragma: no cover (compiled)
    """Each window pixel's label into ``labels`` (row-major, ``width`` a row), and per window row into
    ``foreign`` whether it holds a pixel of another marker label than ``own`` (only blob pixels next
    to one have contacts). Chroma is looked up for blob pixels only."""
    for y in range(height):
        row = words[y0 + y]
        start = y * width
        other = False
        for x in range(width):
            label = label_table[row[x0 + x] & RGB_BITS]
            labels[start + x] = label
            other |= (label != own) & (label != none_label)
        foreign[y] = other


@numba.njit(cache=True, nogil=True)
def _label_runs(labels, width, height, own, runs):  # pragma: no cover (compiled)
    """The runs of label ``own`` along each row, in raster order, each joined (union-find, the
    earliest run the root) to the runs of the row above that it touches (8-neighbourhood)."""
    count = 0
    above_start = above_end = 0  # the previous row's runs: runs[above_start:above_end]
    for y in range(height):
        row_start = count
        x = 0
        start = y * width
        while x < width:
            if labels[start + x] != own:
                x += 1
                continue
            first = x
            while x < width and labels[start + x] == own:
                x += 1
            runs[count, RUN_Y] = y
            runs[count, RUN_START] = first
            runs[count, RUN_END] = x
            runs[count, RUN_PARENT] = count
            for other in range(above_start, above_end):
                if runs[other, RUN_START] <= x and first <= runs[other, RUN_END]:
                    _join(runs, other, count)
            count += 1
        above_start, above_end = row_start, count
    return count


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _root(runs, run):  # pragma: no cover (compiled)
    while runs[run, RUN_PARENT] != run:
        runs[run, RUN_PARENT] = runs[runs[run, RUN_PARENT], RUN_PARENT]
        run = runs[run, RUN_PARENT]
    return run


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _join(runs, a, b):  # pragma: no cover (compiled)
    root_a, root_b = _root(runs, a), _root(runs, b)
    if root_a < root_b:
        runs[root_b, RUN_PARENT] = root_a
    elif root_b < root_a:
        runs[root_a, RUN_PARENT] = root_b


@numba.njit(cache=True, nogil=True)
def _root_runs(runs, count):  # pragma: no cover (compiled)
    """Number each run's blob (blobs in the order of their first run, i.e. of their first pixel in
    raster order); the number of blobs."""
    blobs = 0
    for run in range(count):
        root = _root(runs, run)
        if root == run:
            runs[run, RUN_BLOB] = blobs
            blobs += 1
        else:
            runs[run, RUN_BLOB] = runs[root, RUN_BLOB]
    return blobs


@numba.njit(cache=True, nogil=True)
def _run_stats(runs, count, blobs, words, chroma_table, x0, y0, window, first_row, stats):  # pragma: no cover (compiled)
    """The rows of statistics (see :func:`scan_windows`) of the ``blobs`` blobs of the runs, into
    ``stats`` from row ``first_row``; the smallest chroma of their pixels. Every sum is of integers
    below 2^53, so exact: the same whatever order the pixels are added in."""
    for blob in range(blobs):
        stats[first_row + blob, WINDOW] = window
        stats[first_row + blob, PIXELS:] = 0.0
    least = 255
    for run in range(count):
        blob = stats[first_row + runs[run, RUN_BLOB]]
        y, start, end = y0 + runs[run, RUN_Y], x0 + runs[run, RUN_START], x0 + runs[run, RUN_END]
        if blob[PIXELS] == 0.0:
            blob[X0], blob[Y0], blob[X1] = start, y, end
        blob[X0], blob[X1], blob[Y1] = min(blob[X0], start), max(blob[X1], end), y + 1
        line = words[y]
        weight = weight_x = 0
        for x in range(start, end):
            c = np.int64(chroma_table[line[x] & RGB_BITS])
            least = min(least, c)
            weight += c
            weight_x += c * x
        length = end - start
        blob[PIXELS] += length
        blob[SUM_X] += length * (start + end - 1) // 2
        blob[SUM_Y] += length * y
        blob[CHROMA] += weight
        blob[CHROMA_X] += weight_x
        blob[CHROMA_Y] += weight * y
    return least


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _run_contacts(labels, width, height, own, none_label, run, first_row, x0, y0, contacts, touching, seen):  # pragma: no cover (compiled)
    """Append the contacts (see :func:`scan_windows`) of the pixels of one run; the new count.
    ``seen``: room for the (up to 8) distinct other labels next to a pixel."""
    y = run[RUN_Y]
    row = first_row + run[RUN_BLOB]
    for x in range(run[RUN_START], run[RUN_END]):
        distinct = 0
        for dy in range(-1, 2):
            ny = y + dy
            if ny < 0 or ny >= height:
                continue
            for dx in range(-1, 2):
                nx = x + dx
                if nx < 0 or nx >= width:
                    continue
                other = labels[ny * width + nx]
                if other == own or other == none_label:
                    continue
                new = True
                for i in range(distinct):
                    if seen[i] == other:
                        new = False
                if new:
                    seen[distinct] = other
                    distinct += 1
                    contacts[touching, 0] = row
                    contacts[touching, 1] = x0 + x
                    contacts[touching, 2] = y0 + y
                    contacts[touching, 3] = other
                    touching += 1
    return touching


@numba.njit(cache=True, nogil=True)
def _doubled(rows):  # pragma: no cover (compiled)
    """``rows`` copied into an array twice as long."""
    bigger = np.empty((2 * rows.shape[0], rows.shape[1]), dtype=rows.dtype)
    bigger[: rows.shape[0]] = rows
    return bigger


def packed_words(image: np.ndarray) -> np.ndarray:
    """An RGB or RGBA uint8 image as (H, W) little-endian 32-bit words R | G << 8 | B << 16 (| A << 24):
    a view of an RGBA image with packed pixels (the GL buffer's, rows reversed included), else a copy."""
    if image.shape[2] == 4 and image.strides[1:] == (4, 1):
        return image.view(np.uint32)[..., 0]
    if image.shape[2] == 4:
        return np.ascontiguousarray(image).view(np.uint32)[..., 0]
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2RGBA).view(np.uint32)[..., 0]


#: OpenCV's RGB -> grey for 8-bit images: (9798 R + 19235 G + 3735 B + 2^14) >> 15 (checked against
#: cv2.cvtColor on every colour by the tests).
GREY_R, GREY_G, GREY_B, GREY_SHIFT = 9798, 19235, 3735, 15


@numba.njit(cache=True, nogil=True)
def silhouette_scan(words, x0, y0, x1, y1, threshold):  # pragma: no cover (compiled)
    """The pixels brighter than ``threshold`` (OpenCV's grey level) in the window [x0, x1) x [y0, y1)
    of an image given as (H, W) little-endian RGBA words: (count, box (x0, y0, x1, y1) of them in the
    image, edge points).

    Edge points (M, 2) are the midpoints between each inside and outside pixel pair,
    along rows first, then along columns, each in raster order (as ``cv2.findNonZero``
    on the XOR of the shifted masks lists them); none when either kind is absent.
    Per row, one loop the compiler vectorises makes the mask (in 32-bit integers:
    grey > threshold is the weighted channel sum reaching ``_bright_sum(threshold)``)
    and marks where it changes along the row and from the row above; the edges are
    read off those marks, eight pixels skipped at a time where none changes (most of a row).
    """
    width, height = x1 - x0, y1 - y0
    limit = _bright_sum(threshold)
    padded = (width + 7) // 8 * 8
    masks = np.zeros((2, width), dtype=np.uint8)  # this row's and the previous row's
    changes = np.zeros(padded, dtype=np.uint8)  # bit 0: differs from the pixel left, bit 1: from the one above
    rows = np.empty((2 * height + 8, 2))  # edges along rows, grown by doubling
    columns = np.empty((2 * width + 8, 2))  # edges along columns
    along_rows = along_columns = count = 0
    low_x, low_y, high_x, high_y = width, height, -1, -1
    for y in range(height):
        while along_rows + width > rows.shape[0]:  # room for this row's edges (grown outside the inner
            rows = _doubled(rows)  # loops, where a reassignable array slows every store)
        while along_columns + width > columns.shape[0]:
            columns = _doubled(columns)
        mask = masks[y % 2]
        bright = _mark_row(words[y0 + y, x0:x1], limit, mask, masks[1 - y % 2] if y > 0 else mask, changes)
        along, along_columns, first, last = _row_edges(changes, x0, y0 + y, rows, along_rows, columns, along_columns)
        if bright:
            count += bright
            low_x = min(low_x, 0 if mask[0] else first)
            high_x = max(high_x, width - 1 if mask[width - 1] else last - 1)
            low_y, high_y = min(low_y, y), y
        along_rows = along
    points = np.empty((0, 2))
    if along_rows and along_columns:
        points = np.concatenate((rows[:along_rows], columns[:along_columns]))
    box = (x0 + low_x, y0 + low_y, x0 + high_x + 1, y0 + high_y + 1) if count else (x0, y0, x0, y0)
    return count, box, points


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _bright_sum(threshold):  # pragma: no cover (compiled)
    """The least GREY_R R + GREY_G G + GREY_B B of a pixel whose grey level (that sum plus 2^14,
    shifted right by 15) exceeds ``threshold``, clipped to [0, 2^24] (2^24: no pixel)."""
    limit = ((threshold + 1) << GREY_SHIFT) - (1 << (GREY_SHIFT - 1))
    return np.uint32(min(max(limit, 0), 1 << 24))


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _mark_row(line, limit, mask, above, changes):  # pragma: no cover (compiled)
    """``mask`` 1 where a pixel of ``line`` (RGBA words) is bright (weighted sum >= ``limit``), and
    ``changes`` (see :func:`silhouette_scan`) against ``above``; the number of bright pixels."""
    bright = 0
    for x in range(line.shape[0]):
        word = line[x]
        weighted = (
            np.uint32(GREY_R) * (word & np.uint32(255))
            + np.uint32(GREY_G) * ((word >> np.uint32(8)) & np.uint32(255))
            + np.uint32(GREY_B) * ((word >> np.uint32(16)) & np.uint32(255))
        )
        mask[x] = weighted >= limit
        bright += mask[x]
    changes[0] = (mask[0] != above[0]) << 1
    for x in range(1, line.shape[0]):
        changes[x] = (mask[x] != mask[x - 1]) | ((mask[x] != above[x]) << 1)
    return bright


@numba.njit(cache=True, nogil=True, inline="always")  # called per row or run: no call overhead
def _row_edges(changes, x0, y, rows, along_rows, columns, along_columns):  # pragma: no cover (compiled)
    """Append row ``y``'s edges along the row to ``rows`` and those with the row above to ``columns``
    (see :func:`silhouette_scan`), skipping eight unchanged pixels at a time. Returns the new counts
    and the first and last x where the row changes along itself (-1 if nowhere)."""
    first = last = -1
    for i in range(changes.shape[0] // 8):
        if (changes[8 * i] | changes[8 * i + 1] | changes[8 * i + 2] | changes[8 * i + 3]
                | changes[8 * i + 4] | changes[8 * i + 5] | changes[8 * i + 6] | changes[8 * i + 7]) == 0:
            continue
        for x in range(8 * i, 8 * i + 8):
            change = changes[x]
            if change & 1:
                rows[along_rows, 0] = x0 + x - 0.5
                rows[along_rows, 1] = y
                along_rows += 1
                first = x if first < 0 else first
                last = x
            if change & 2:
                columns[along_columns, 0] = x0 + x
                columns[along_columns, 1] = y - 0.5
                along_columns += 1
    return along_rows, along_columns, first, last


@numba.njit(cache=True, nogil=True)
def grown_silhouette(words, x0, y0, x1, y1, threshold, step):  # pragma: no cover (compiled)
    """The bright silhouette seen from the window [x0, x1) x [y0, y1), the window grown by ``step``
    while the silhouette reaches one of its sides (up to 16 times): (whether it settled inside the
    image, then :func:`silhouette_scan`'s count, box and edge points). Not settled when it reaches
    the image border (the silhouette is cut) or still grows after 16 times."""
    height, width = words.shape
    for _ in range(16):
        count, box, points = silhouette_scan(words, x0, y0, x1, y1, threshold)
        left, top = count > 0 and box[0] == x0, count > 0 and box[1] == y0
        right, bottom = count > 0 and box[2] == x1, count > 0 and box[3] == y1
        if (left and x0 == 0) or (top and y0 == 0) or (right and x1 == width) or (bottom and y1 == height):
            return False, count, box, points
        if not (left or top or right or bottom):
            return True, count, box, points
        x0 = max(0, x0 - step) if left else x0
        y0 = max(0, y0 - step) if top else y0
        x1 = min(width, x1 + step) if right else x1
        y1 = min(height, y1 + step) if bottom else y1
    return False, 0, (x0, y0, x0, y0), np.empty((0, 2))


@numba.njit(cache=True, nogil=True)
def unit_rays(points, fx, fy, cx, cy, skew):  # pragma: no cover (compiled)
    """Unit rays (M, 3) through pixels (M, 2) of a camera K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]:
    what ``Camera.pixel_to_ray`` gives, in one pass."""
    rays = np.empty((points.shape[0], 3))
    for i in range(points.shape[0]):
        y = (points[i, 1] - cy) / fy
        x = (points[i, 0] - cx - skew * y) / fx
        norm = np.sqrt(x * x + y * y + 1.0)
        rays[i, 0] = x / norm
        rays[i, 1] = y / norm
        rays[i, 2] = 1.0 / norm
    return rays


@numba.njit(cache=True, nogil=True)
def contact_bows(contacts, centres):  # pragma: no cover (compiled)
    """The bow (px) of each common edge listed in ``contacts`` (rows: blob row, x, y, other label),
    towards its blob's centre (``centres`` (B, 2), NaN for blobs to skip): (G, 3) rows of blob row,
    other label, bow, one per (blob, other) in order of first appearance.

    As :func:`vsim.vision.detect.bow`: the chord joins the first farthest-apart pair of edge
    points (row-major over (i, j), so i < j), and the bow is the mean height of the edge
    points over it, positive towards the centre; 0 for edges of fewer than 3 points.
    """
    count = contacts.shape[0]
    done = np.zeros(count, dtype=np.bool_)
    result = np.empty((count, 3))
    groups = 0
    members = np.empty(count, dtype=np.int64)
    for start in range(count):
        row, other = contacts[start, 0], contacts[start, 3]
        if done[start] or np.isnan(centres[row, 0]):
            continue
        size = 0
        for i in range(start, count):
            if not done[i] and contacts[i, 0] == row and contacts[i, 3] == other:
                done[i] = True
                members[size] = i
                size += 1
        result[groups, 0] = row
        result[groups, 1] = other
        result[groups, 2] = _edge_bow(contacts, members[:size], centres[row, 0], centres[row, 1])
        groups += 1
    return result[:groups]


@numba.njit(cache=True, nogil=True)
def _edge_bow(contacts, members, centre_x, centre_y):  # pragma: no cover (compiled)
    size = members.shape[0]
    if size < 3:
        return 0.0
    best, first, last = -1, 0, 0
    for a in range(size):
        ax, ay = contacts[members[a], 1], contacts[members[a], 2]
        for b in range(a + 1, size):
            dx, dy = ax - contacts[members[b], 1], ay - contacts[members[b], 2]
            distance = dx * dx + dy * dy
            if distance > best:
                best, first, last = distance, a, b
    fx, fy = float(contacts[members[first], 1]), float(contacts[members[first], 2])
    lx, ly = float(contacts[members[last], 1]), float(contacts[members[last], 2])
    length = np.hypot(lx - fx, ly - fy)
    nx, ny = (fy - ly) / length, (lx - fx) / length
    if (centre_x - fx) * nx + (centre_y - fy) * ny < 0:
        nx, ny = -nx, -ny
    sum_x = sum_y = 0.0
    for a in range(size):
        sum_x += contacts[members[a], 1]
        sum_y += contacts[members[a], 2]
    return ((sum_x - size * fx) * nx + (sum_y - size * fy) * ny) / size


#: Status codes of :func:`measure_windows` (indices into ``STATUS_NAMES``, the detector's statuses).
FOUND, NOT_SEEN, TOO_SMALL, BORDER, AMBIGUOUS, OCCLUDED, INDISTINGUISHABLE = range(7)
STATUS_NAMES = ("found", "not_seen", "too_small", "border", "ambiguous", "occluded", "indistinguishable")
#: Columns of the blobs :func:`measure_windows` keeps: label, centroid x and y, area, box x0, y0, x1, y1.
LABEL, CENTRE_X, CENTRE_Y, AREA, BOX_X0, BOX_Y0, BOX_X1, BOX_Y1 = range(8)
BLOB_COLUMNS = 8
#: Limits (``limits`` of :func:`measure_windows`): fragment area, min area, border px, bow px.
FRAGMENT_AREA, MIN_AREA, BORDER_PX, BOW_PX = range(4)
GROWTH_ROUNDS = 8  # a window grows at most this many times


@numba.njit(cache=True, nogil=True)
def measure_windows(words, windows, window_labels, step, label_table, chroma_table, none_label, distinguishable, limits):  # pragma: no cover (compiled)
    """The detection from the blobs in ``windows`` (one per label, :func:`scan_windows`'s arguments),
    in one call: what :class:`vsim.vision.detect.MarkerDetector` did in Python per blob before.

    A window that a blob reaches the side of (not at the image border) grows by ``step``
    there and is scanned again (up to ``GROWTH_ROUNDS`` times), its blobs counting only
    once it holds them whole; blobs under ``limits[FRAGMENT_AREA]`` pixels are ignored.
    Centroids are chroma-weighted where some blob pixel of the scan has less than full
    chroma (anti-aliasing), area then being the chroma sum / 255. Each feature's status
    is then as the module docstring of :mod:`vsim.vision.detect` says, from the blobs of
    its label and their common edges with other markers (their bows, :func:`contact_bows`).

    Returns pixels (N, 2) (NaN unless found), area (N,), boxes (N, 4) int64 (-1: no blob),
    status codes (N,) int64 (``STATUS_NAMES``), visible (N,) bool, and whether every window
    settled with a blob of its label (else a tracked window lost its marker).
    """
    height, width = words.shape
    blobs = np.empty((16, BLOB_COLUMNS))
    edges = np.empty((16, 3))  # final blob, other label, bow of their common edge
    kept = joined = 0
    pending, labels = windows, window_labels
    for _ in range(GROWTH_ROUNDS):
        if pending.shape[0] == 0:
            break
        stats, contacts, least_chroma = scan_windows(words, pending, labels, label_table, chroma_table, none_label)
        grown, is_grown = _grown_windows(stats, pending, step, width, height)
        while kept + stats.shape[0] > blobs.shape[0]:
            blobs = _doubled(blobs)
        centres = np.full((stats.shape[0], 2), np.nan)
        final = np.full(stats.shape[0], -1, dtype=np.int64)
        kept = _keep_blobs(stats, labels, is_grown, least_chroma < 255, limits[FRAGMENT_AREA], blobs, kept, centres, final)
        if contacts.shape[0]:
            bows = contact_bows(contacts, centres)
            while joined + bows.shape[0] > edges.shape[0]:
                edges = _doubled(edges)
            for g in range(bows.shape[0]):
                edges[joined, 0] = final[int(bows[g, 0])]
                edges[joined, 1] = bows[g, 1]
                edges[joined, 2] = bows[g, 2]
                joined += 1
        pending, labels = _chosen_rows(grown, is_grown), labels[is_grown]
    seen = np.zeros(distinguishable.shape[0], dtype=np.bool_)
    for b in range(kept):
        seen[int(blobs[b, LABEL])] = True
    settled = pending.shape[0] == 0 and seen.sum() >= windows.shape[0]
    pixels, area, boxes, status = _assign(blobs[:kept], edges[:joined], distinguishable, limits, width, height)
    return pixels, area, boxes, status, status == FOUND, settled


@numba.njit(cache=True, nogil=True)
def _grown_windows(stats, windows, step, width, height):  # pragma: no cover (compiled)
    """``windows`` pushed out by ``step`` on each side a blob of theirs reaches (inside the image; the
    union over their blobs), and which of them grew."""
    grown = windows.copy()
    is_grown = np.zeros(windows.shape[0], dtype=np.bool_)
    for row in range(stats.shape[0]):
        index = int(stats[row, WINDOW])
        x0, y0, x1, y1 = windows[index, 0], windows[index, 1], windows[index, 2], windows[index, 3]
        wider = (
            max(0, x0 - step) if int(stats[row, X0]) == x0 else x0,
            max(0, y0 - step) if int(stats[row, Y0]) == y0 else y0,
            min(width, x1 + step) if int(stats[row, X1]) == x1 else x1,
            min(height, y1 + step) if int(stats[row, Y1]) == y1 else y1,
        )
        if wider == (x0, y0, x1, y1):
            continue
        if is_grown[index]:
            wider = (min(wider[0], grown[index, 0]), min(wider[1], grown[index, 1]),
                     max(wider[2], grown[index, 2]), max(wider[3], grown[index, 3]))
        grown[index, 0], grown[index, 1], grown[index, 2], grown[index, 3] = wider
        is_grown[index] = True
    return grown, is_grown


@numba.njit(cache=True, nogil=True)
def _keep_blobs(stats, labels, is_grown, weighted, fragment_area, blobs, kept, centres, final):  # pragma: no cover (compiled)
    """Append to ``blobs`` (from row ``kept``) the blobs of the windows that did not grow and are no
    fragments, in order; their centroids into ``centres`` and their row in ``blobs`` into ``final``
    (by stats row). Returns the new number of blobs."""
    for row in range(stats.shape[0]):
        index = int(stats[row, WINDOW])
        pixels = stats[row, PIXELS]
        if is_grown[index] or pixels < fragment_area:
            continue
        if weighted:
            weight = stats[row, CHROMA]
            x, y, area = stats[row, CHROMA_X] / weight, stats[row, CHROMA_Y] / weight, weight / 255.0
        else:
            x, y, area = stats[row, SUM_X] / pixels, stats[row, SUM_Y] / pixels, pixels
        blob = blobs[kept]
        blob[LABEL] = labels[index]
        blob[CENTRE_X], blob[CENTRE_Y], blob[AREA] = x, y, area
        blob[BOX_X0], blob[BOX_Y0], blob[BOX_X1], blob[BOX_Y1] = stats[row, X0], stats[row, Y0], stats[row, X1], stats[row, Y1]
        centres[row, 0], centres[row, 1] = x, y
        final[row] = kept
        kept += 1
    return kept


@numba.njit(cache=True, nogil=True)
def _chosen_rows(rows, chosen):  # pragma: no cover (compiled)
    picked = np.empty((chosen.sum(), rows.shape[1]), dtype=rows.dtype)
    count = 0
    for i in range(rows.shape[0]):
        if chosen[i]:
            picked[count] = rows[i]
            count += 1
    return picked


@numba.njit(cache=True, nogil=True)
def _assign(blobs, edges, distinguishable, limits, width, height):  # pragma: no cover (compiled)
    """Per feature: pixel, area, box and status code from the kept blobs and their common edges."""
    features = distinguishable.shape[0]
    pixels = np.full((features, 2), np.nan)
    area = np.zeros(features)
    boxes = np.full((features, 4), -1, dtype=np.int64)
    status = np.full(features, NOT_SEEN, dtype=np.int64)
    count = np.zeros(features, dtype=np.int64)
    single = np.zeros(features, dtype=np.int64)
    largest = np.full(features, -np.inf)  # the largest blob area of each label
    for b in range(blobs.shape[0]):
        k = int(blobs[b, LABEL])
        box = (int(blobs[b, BOX_X0]), int(blobs[b, BOX_Y0]), int(blobs[b, BOX_X1]), int(blobs[b, BOX_Y1]))
        if count[k]:
            box = (min(box[0], boxes[k, 0]), min(box[1], boxes[k, 1]), max(box[2], boxes[k, 2]), max(box[3], boxes[k, 3]))
        boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3] = box
        count[k] += 1
        single[k] = b
        largest[k] = max(largest[k], blobs[b, AREA])
    for k in range(features):
        if count[k] > 1:
            status[k] = AMBIGUOUS
        elif count[k] == 1:
            b = single[k]
            area[k] = blobs[b, AREA]
            status[k] = _blob_status(blobs, b, edges, count, largest, limits, width, height)
            if status[k] == FOUND:
                pixels[k, 0], pixels[k, 1] = blobs[b, CENTRE_X], blobs[b, CENTRE_Y]
        if not distinguishable[k]:
            status[k] = INDISTINGUISHABLE
    return pixels, area, boxes, status


@numba.njit(cache=True, nogil=True)
def _blob_status(blobs, b, edges, count, largest, limits, width, height):  # pragma: no cover (compiled)
    """The status of the one blob ``b`` of its label: cut by the border, too small, behind a marker
    it touches (its common edge bowing into it by more than ``limits[BOW_PX]``, or, where the edge
    bows less either way, it is the smaller of the two), else found."""
    margin = limits[BORDER_PX]
    x0, y0, x1, y1 = blobs[b, BOX_X0], blobs[b, BOX_Y0], blobs[b, BOX_X1], blobs[b, BOX_Y1]
    if x0 < margin or y0 < margin or x1 > width - margin or y1 > height - margin:
        return BORDER
    if blobs[b, AREA] < limits[MIN_AREA]:
        return TOO_SMALL
    for e in range(edges.shape[0]):
        other = int(edges[e, 1])
        if edges[e, 0] != b or count[other] == 0:
            continue
        bulge = edges[e, 2]
        behind = bulge > 0.0 if abs(bulge) > limits[BOW_PX] else blobs[b, AREA] < largest[other]
        if behind:
            return OCCLUDED
    return FOUND


@numba.njit(cache=True, nogil=True)
def predicted_windows(boxes, before, wanted, width, height):  # pragma: no cover (compiled)
    """Where to look for the blobs of features ``wanted`` that were in ``boxes`` (N, 4) x0, y0, x1, y1
    and before that in ``before`` (x0 < 0 where unknown): each box moved by its last displacement and
    widened by a margin of 2 px, an eighth of its size and half the displacement, inside the image.
    Returns (whether every wanted feature has a window, windows (K, 4), the largest margin, at least
    2: the step to grow the windows by); not every one has a window where a feature had no blob or
    nothing of its window is left inside the image."""
    windows = np.empty((wanted.shape[0], 4), dtype=np.int64)
    step = 2
    for i in range(wanted.shape[0]):
        k = wanted[i]
        x0, y0, x1, y1 = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        if x0 < 0:
            return False, windows, step
        dx = dy = 0
        if before[k, 0] >= 0:
            dx = (x0 + x1 - before[k, 0] - before[k, 2]) // 2
            dy = (y0 + y1 - before[k, 1] - before[k, 3]) // 2
        margin = 2 + max(x1 - x0, y1 - y0) // 8 + max(abs(dx), abs(dy)) // 2
        window = (
            max(0, x0 + dx - margin), max(0, y0 + dy - margin), min(width, x1 + dx + margin), min(height, y1 + dy + margin)
        )
        if window[2] <= window[0] or window[3] <= window[1]:
            return False, windows, step
        windows[i, 0], windows[i, 1], windows[i, 2], windows[i, 3] = window
        step = max(step, margin)
    return True, windows, step


@numba.njit(cache=True, nogil=True)
def fit_pixel_circle(points, fx, fy, cx, cy, skew, outlier, min_points):  # pragma: no cover (compiled)
    """:func:`fit_ray_circle` on the unit rays (:func:`unit_rays`) of pixels (M, 2)."""
    return fit_ray_circle(unit_rays(points, fx, fy, cx, cy, skew), outlier, min_points)


@numba.njit(cache=True, nogil=True)
def fit_ray_circle(rays, outlier, min_points):  # pragma: no cover (compiled)
    """:func:`vsim.vision.sphere_fit.fit_image_circle` in one call: the plane s . r = c fitted to unit
    rays (M, 3) by total least squares, rays farther than max(``outlier``, 3 sigma) rad from the
    circle dropped and the plane refit until the inliers settle (at most 4 fits). Returns (fitted,
    lambda = sqrt(1 - c^2), s, rms rad of the inliers, inlier count); not fitted when fewer than
    max(``min_points``, 3) rays remain or c is not in (0, 1).

    The plane is :func:`plane_fit`'s (the same as ``fit_circle``'s OpenCV fit to rounding)."""
    count = rays.shape[0]
    keep = np.ones(count, dtype=np.bool_)
    kept = count
    distance = np.empty(count)
    centre = np.zeros(3)
    offset = 0.0
    for _ in range(4):
        if kept < max(min_points, 3):
            return False, 0.0, centre, 0.0, 0
        centre, offset = plane_fit(rays, keep)
        if not 0.0 < offset < 1.0:
            return False, 0.0, centre, 0.0, 0
        scale = np.sqrt(1.0 - offset * offset)  # a residual over lambda: the angle (rad) from the circle
        total = 0.0
        for i in range(count):
            distance[i] = (rays[i, 0] * centre[0] + rays[i, 1] * centre[1] + rays[i, 2] * centre[2] - offset) / scale
            if keep[i]:
                total += abs(distance[i])
        limit = max(outlier, 3.0 * 1.2533 * total / kept)  # Gaussian: E|x| = 0.80 sigma
        settled = True
        kept = 0
        for i in range(count):
            inside = abs(distance[i]) <= limit
            settled &= inside == keep[i]
            keep[i] = inside
            kept += inside
        if settled:
            break
    squares = 0.0
    for i in range(count):
        if keep[i]:
            squares += distance[i] * distance[i]
    return True, np.sqrt(1.0 - offset * offset), centre, np.sqrt(squares / kept), kept


@numba.njit(cache=True, nogil=True)
def plane_fit(rays, keep):  # pragma: no cover (compiled)
    """Total least squares plane s . r = c to the rays (M, 3) where ``keep``: (s, c) with |s| = 1 and
    c >= 0; s is the eigenvector of the rays' scatter about their mean with the smallest eigenvalue."""
    mean = np.zeros(3)
    kept = 0
    for i in range(rays.shape[0]):
        if keep[i]:
            kept += 1
            for a in range(3):
                mean[a] += rays[i, a]
    mean /= max(kept, 1)
    scatter = np.zeros((3, 3))
    for i in range(rays.shape[0]):
        if keep[i]:
            for a in range(3):
                for b in range(a, 3):
                    scatter[a, b] += (rays[i, a] - mean[a]) * (rays[i, b] - mean[b])
    for a in range(3):
        for b in range(a):
            scatter[a, b] = scatter[b, a]
    normal = _least_eigenvector(scatter)
    offset = normal[0] * mean[0] + normal[1] * mean[1] + normal[2] * mean[2]
    return (normal, offset) if offset >= 0.0 else (-normal, -offset)


@numba.njit(cache=True, nogil=True)
def _least_eigenvector(matrix):  # pragma: no cover (compiled)
    """The unit eigenvector of a symmetric 3x3 matrix (overwritten) with the smallest eigenvalue:
    cyclic Jacobi rotations until the off-diagonal part vanishes to rounding."""
    vectors = np.eye(3)
    for _ in range(50):
        off = abs(matrix[0, 1]) + abs(matrix[0, 2]) + abs(matrix[1, 2])
        diagonal = abs(matrix[0, 0]) + abs(matrix[1, 1]) + abs(matrix[2, 2])
        if off <= 1e-18 * diagonal or off == 0.0:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if matrix[p, q] != 0.0:
                _rotate(matrix, vectors, p, q)
    least = 0
    for a in range(1, 3):
        if matrix[a, a] < matrix[least, least]:
            least = a
    return vectors[:, least].copy()


@numba.njit(cache=True, nogil=True)
def _rotate(matrix, vectors, p, q):  # pragma: no cover (compiled)
    """One Jacobi rotation zeroing ``matrix[p, q]`` (Numerical Recipes' jacobi), applied to ``vectors``'s columns."""
    theta = (matrix[q, q] - matrix[p, p]) / (2.0 * matrix[p, q])
    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
    if theta < 0.0:
        t = -t
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    for k in range(3):  # columns p and q, then rows p and q: A <- J^T A J
        akp, akq = matrix[k, p], matrix[k, q]
        matrix[k, p], matrix[k, q] = c * akp - s * akq, s * akp + c * akq
    for k in range(3):
        apk, aqk = matrix[p, k], matrix[q, k]
        matrix[p, k], matrix[q, k] = c * apk - s * aqk, s * apk + c * aqk
    for k in range(3):
        vkp, vkq = vectors[k, p], vectors[k, q]
        vectors[k, p], vectors[k, q] = c * vkp - s * vkq, s * vkp + c * vkq


@numba.njit(cache=True, nogil=True)
def tracked_circle(words, last, before, threshold, fx, fy, cx, cy, skew, outlier, min_points):  # pragma: no cover (compiled)
    """The sphere's outline looked for near its last silhouette box and its circle fitted, in one call
    (what :class:`vsim.vision.sphere_fit.SphereMeter` does frame to frame): the window
    :func:`predicted_windows` gives for ``last`` (1, 4) and ``before`` (1, 4), the silhouette grown
    from it (:func:`grown_silhouette`), the circle of its edge points (:func:`fit_pixel_circle`,
    when there are at least ``min_points``). Returns (tracked: a silhouette settled in the window,
    else a search is needed; its box; whether a circle was fitted; lambda; s)."""
    height, width = words.shape
    followed, windows, step = predicted_windows(last, before, np.zeros(1, dtype=np.int64), width, height)
    centre = np.zeros(3)
    if not followed:
        return False, (0, 0, 0, 0), False, 0.0, centre
    x0, y0, x1, y1 = windows[0, 0], windows[0, 1], windows[0, 2], windows[0, 3]
    settled, count, box, points = grown_silhouette(words, x0, y0, x1, y1, threshold, step)
    if not settled or count == 0:
        return False, box, False, 0.0, centre
    if points.shape[0] == 0 or points.shape[0] < min_points:
        return True, box, False, 0.0, centre
    fitted, radius, centre, _, _ = fit_pixel_circle(points, fx, fy, cx, cy, skew, outlier, min_points)
    return True, box, fitted, radius, centre


@numba.njit(cache=True, nogil=True)
def measure_tracked(words, boxes, before, wanted, label_table, chroma_table, none_label, distinguishable, limits):  # pragma: no cover (compiled)
    """:func:`measure_windows` in the windows :func:`predicted_windows` gives for features ``wanted``
    from their last boxes and the ones before, in one call: its results, the last being whether
    every wanted feature had a window and it settled with a blob of its label (else a search is
    needed, and the other results mean nothing)."""
    height, width = words.shape
    followed, windows, step = predicted_windows(boxes, before, wanted, width, height)
    if not followed:
        windows, wanted = windows[:0], wanted[:0]
    pixels, area, found, status, visible, settled = measure_windows(
        words, windows, wanted, step, label_table, chroma_table, none_label, distinguishable, limits
    )
    return pixels, area, found, status, visible, followed and settled
