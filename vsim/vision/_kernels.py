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
    """
    largest = 1
    for k in range(windows.shape[0]):
        largest = max(largest, (windows[k, 2] - windows[k, 0]) * (windows[k, 3] - windows[k, 1]))
    stats = np.empty((16, STATS))  # grown by doubling: large arrays made per call cost page faults
    contacts = np.empty((64, 4), dtype=np.int64)
    stack = np.empty((largest, 2), dtype=np.int64)
    blobs = 0
    touching = 0
    least_chroma = 255
    for k in range(windows.shape[0]):
        x0, y0, x1, y1 = windows[k, 0], windows[k, 1], windows[k, 2], windows[k, 3]
        width, height = x1 - x0, y1 - y0
        own = window_labels[k]
        labels = np.empty((height, width), dtype=np.uint8)
        chroma = np.empty((height, width), dtype=np.uint8)
        for y in range(height):
            row = words[y0 + y]
            for x in range(width):
                colour = row[x0 + x] & RGB_BITS
                labels[y, x] = label_table[colour]
                chroma[y, x] = chroma_table[colour]
        blob_of = np.full((height, width), -1, dtype=np.int64)
        first_blob = blobs
        for y in range(height):
            for x in range(width):
                if labels[y, x] != own or blob_of[y, x] >= 0:
                    continue
                if blobs == stats.shape[0]:
                    stats = _doubled(stats)
                row = blobs
                blobs += 1
                count = 0
                sum_x = sum_y = weight = weight_x = weight_y = 0.0
                low_x, low_y, high_x, high_y = x, y, x, y
                blob_of[y, x] = row
                stack[0, 0] = y
                stack[0, 1] = x
                top = 1
                while top > 0:
                    top -= 1
                    py = stack[top, 0]
                    px = stack[top, 1]
                    c = chroma[py, px]
                    least_chroma = min(least_chroma, c)
                    count += 1
                    sum_x += x0 + px
                    sum_y += y0 + py
                    weight += c
                    weight_x += c * (x0 + px)
                    weight_y += c * (y0 + py)
                    low_x, low_y = min(low_x, px), min(low_y, py)
                    high_x, high_y = max(high_x, px), max(high_y, py)
                    for dy in range(-1, 2):
                        ny = py + dy
                        if ny < 0 or ny >= height:
                            continue
                        for dx in range(-1, 2):
                            nx = px + dx
                            if nx < 0 or nx >= width or blob_of[ny, nx] >= 0 or labels[ny, nx] != own:
                                continue
                            blob_of[ny, nx] = row
                            stack[top, 0] = ny
                            stack[top, 1] = nx
                            top += 1
                box = (x0 + low_x, y0 + low_y, x0 + high_x + 1, y0 + high_y + 1)
                _store_blob(stats[row], k, box, count, sum_x, sum_y, weight, weight_x, weight_y)
        if blobs == first_blob:
            continue
        seen = np.empty(8, dtype=np.int64)
        for y in range(height):
            while touching + 8 * width > contacts.shape[0]:  # room for a row's contacts
                contacts = _doubled(contacts)
            for x in range(width):
                if labels[y, x] != own:
                    continue
                distinct = 0
                for dy in range(-1, 2):
                    ny = y + dy
                    if ny < 0 or ny >= height:
                        continue
                    for dx in range(-1, 2):
                        nx = x + dx
                        if nx < 0 or nx >= width:
                            continue
                        other = labels[ny, nx]
                        if other == own or other == none_label:
                            continue
                        new = True
                        for i in range(distinct):
                            if seen[i] == other:
                                new = False
                        if new:
                            seen[distinct] = other
                            distinct += 1
                            contacts[touching, 0] = blob_of[y, x]
                            contacts[touching, 1] = x0 + x
                            contacts[touching, 2] = y0 + y
                            contacts[touching, 3] = other
                            touching += 1
    return stats[:blobs], contacts[:touching], least_chroma


@numba.njit(cache=True, nogil=True)
def _store_blob(stats, window, box, count, sum_x, sum_y, weight, weight_x, weight_y):  # pragma: no cover (compiled)
    """Write one blob's row of statistics (column by column: see the module's column names)."""
    stats[WINDOW] = window
    stats[X0] = box[0]
    stats[Y0] = box[1]
    stats[X1] = box[2]
    stats[Y1] = box[3]
    stats[PIXELS] = count
    stats[SUM_X] = sum_x
    stats[SUM_Y] = sum_y
    stats[CHROMA] = weight
    stats[CHROMA_X] = weight_x
    stats[CHROMA_Y] = weight_y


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


def scan(image: np.ndarray, boxes: list[tuple[int, list[int]]], label_table: np.ndarray, chroma_table: np.ndarray, none_label: int):
    """:func:`scan_windows` on an RGB or RGBA image and (label, [x0, y0, x1, y1]) boxes."""
    windows = np.array([box for _, box in boxes], dtype=np.int64).reshape(-1, 4)
    labels = np.array([label for label, _ in boxes], dtype=np.int64)
    return scan_windows(packed_words(image), windows, labels, label_table, chroma_table, none_label)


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
    """
    width, height = x1 - x0, y1 - y0
    above = np.zeros(width, dtype=np.bool_)  # the previous row's pixels
    rows = np.empty((2 * height + 8, 2))  # edges along rows, grown by doubling
    columns = np.empty((2 * width + 8, 2))  # edges along columns
    along_rows = along_columns = count = 0
    low_x, low_y, high_x, high_y = width, height, -1, -1
    half = 1 << (GREY_SHIFT - 1)
    for y in range(height):
        while along_rows + width > rows.shape[0]:  # room for this row's edges (grown outside the inner
            rows = _doubled(rows)  # loop, where a reassignable array slows every store)
        while along_columns + width > columns.shape[0]:
            columns = _doubled(columns)
        line = words[y0 + y]
        left = False
        for x in range(width):
            word = np.int64(line[x0 + x])
            grey = (GREY_R * (word & 255) + GREY_G * ((word >> 8) & 255) + GREY_B * ((word >> 16) & 255) + half) >> GREY_SHIFT
            bright = grey > threshold
            if bright:
                count += 1
                low_x, low_y = min(low_x, x), min(low_y, y)
                high_x, high_y = max(high_x, x), max(high_y, y)
            if x > 0 and bright != left:
                rows[along_rows, 0] = x0 + x - 0.5
                rows[along_rows, 1] = y0 + y
                along_rows += 1
            if y > 0 and bright != above[x]:
                columns[along_columns, 0] = x0 + x
                columns[along_columns, 1] = y0 + y - 0.5
                along_columns += 1
            above[x] = bright
            left = bright
    points = np.empty((0, 2))
    if along_rows and along_columns:
        points = np.concatenate((rows[:along_rows], columns[:along_columns]))
    box = (x0 + low_x, y0 + low_y, x0 + high_x + 1, y0 + high_y + 1) if count else (x0, y0, x0, y0)
    return count, box, points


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
