"""The files ``pacp eval`` writes: rd.json, rd.csv, rd_psnr.png, rd_msssim.png and report.html.

Every file is written atomically (:mod:`pacp_codec.fileio`). Non-finite numbers
(PSNR of a lossless point, MS-SSIM of an image too small for it, a BD delta
that cannot be computed) are written as JSON ``null`` and as empty CSV cells.
See docs/evaluation.md for what each field means.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import io
import json
import math
import platform
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from pacp_codec.codec import Codec
from pacp_codec.errors import ConfigError
from pacp_codec.untrusted import MAX_RECORD_BYTES, excerpt, read_json
from pacp_codec.fileio import atomic_write_bytes, atomic_write_text, recorded_path

from .evaluate import MAE, QUALITY_METRICS, Evaluation, published_quality

RD_FORMAT = "pacp-rd"
RD_VERSION = 1
CSV_FIELDS = ("codec", "label", "param", "image", "width", "height", "bytes", "bpp",
              "psnr", "ms_ssim", "ms_ssim_db", "encode_s", "decode_s")
#: Side of the square crops shown in report.html (smaller images are shown whole).
CROP_SIDE = 160
#: JPEG codecs the crops compare the MAE with, in order of preference.
CROP_JPEG = ("jpeg", "jpeg-cv")


def software_versions() -> dict:
    """Versions of Python, the packages that produce the numbers, and the image libraries behind Pillow."""
    from PIL import features

    versions = {"python": sys.version.split()[0], "platform": platform.platform()}
    for dist in ("pacp", "torch", "compressai", "numpy", "pillow", "opencv-python-headless",
                 "pytorch-msssim", "bjontegaard", "scipy", "matplotlib"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    for feature in ("jpg", "webp", "avif", "jpg_2000"):
        versions[f"pillow:{feature}"] = features.version(feature)
    return versions


def checkpoint_info(codec: Codec) -> dict:
    """Which model made the MAE points: file, SHA-256 of the file, model id, coder, provenance, λ range, precision."""
    path = codec.checkpoint_path
    digest = hashlib.sha256(path.read_bytes()).hexdigest() if path is not None and path.is_file() else None
    return {"path": recorded_path(path) if path else None, "sha256": digest, "model_id": codec.model_id.hex(),
            "coder": "factorized" if codec.context is None else "context", "provenance": codec.provenance,
            "lmbda_range": list(codec.lmbda_range), "precision": codec.precision}


def load_reference(path: str | Path) -> dict:
    """Reads published reference curves: ``{"source": str, "curves": {name: {bpp, psnr_rgb, ms_ssim}}}``."""
    path = Path(path)
    data = read_json(path, "reference R-D file", max_bytes=MAX_RECORD_BYTES)
    try:
        curves = {}
        for name, c in data["curves"].items():
            bpp, psnr_rgb, ssim = (list(map(float, c[k])) for k in ("bpp", "psnr_rgb", "ms_ssim"))
            if not len(bpp) == len(psnr_rgb) == len(ssim):
                raise ValueError(f"curve {name!r}: bpp, psnr_rgb and ms_ssim differ in length")
            curves[str(name)] = {"bpp": bpp, "psnr_rgb": psnr_rgb, "ms_ssim": ssim}
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise ConfigError(f"{path}: not a reference R-D file ({excerpt(exc)})") from None
    return {"path": recorded_path(path), "source": str(data.get("source", "")), "curves": curves}


def _finite(value):
    """JSON-safe copy: non-finite floats become None, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def build_record(ev: Evaluation, curves: dict, bd: list[dict], settings: dict, skipped: list[dict],
                 codec: Codec | None, reference: dict | None) -> dict:
    """The content of rd.json."""
    per_codec = {}
    for name, label in ev.labels.items():
        per_codec[name] = {
            "label": label,
            "param": "lmbda" if name == MAE else settings["sweeps"][name]["param"],
            "mean": curves.get(name, []),
            "points": [{k: v for k, v in p.items() if k != "codec"} for p in ev.points if p["codec"] == name],
        }
    return _finite({
        "format": RD_FORMAT, "version": RD_VERSION,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "settings": settings,
        "software": software_versions(),
        "checkpoint": checkpoint_info(codec) if codec is not None else None,
        "images": [{"name": im.name, "width": im.width, "height": im.height, "notes": im.notes} for im in ev.images],
        "skipped": skipped,
        "codecs": per_codec,
        "bd": bd,
        "reference": reference,
    })


def _csv_text(ev: Evaluation, curves: dict) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()

    def cell(v):
        return "" if isinstance(v, float) and not math.isfinite(v) else v

    for p in ev.points:
        writer.writerow({k: cell(p.get(k, "")) for k in CSV_FIELDS} | {"label": ev.labels[p["codec"]]})
    for name, curve in curves.items():
        for m in curve:
            writer.writerow({k: cell(m.get(k, "")) for k in CSV_FIELDS}
                            | {"codec": name, "label": ev.labels[name], "image": "mean", "bytes": ""})
    return buf.getvalue()


def _plot(curves: dict, labels: dict, metric: str, ylabel: str, reference: dict | None, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10.5, 5.5), dpi=100)
    measured = plt.get_cmap("tab10").colors
    for i, (name, curve) in enumerate(curves.items()):
        pts = [(p["bpp"], p[metric]) for p in curve if math.isfinite(p[metric])]
        if pts:
            ax.plot(*zip(*sorted(pts)), marker="os^vDP*X"[i % 8], markersize=4, color=measured[i % 10],
                    linewidth=2.2 if name == MAE else 1.3, label=labels[name], zorder=3 if name == MAE else 2)
    if reference:
        published = plt.get_cmap("Set2").colors
        for i, (name, c) in enumerate(reference["curves"].items()):
            ax.plot(c["bpp"], published_quality(c, metric), linestyle="--", linewidth=1, color=published[i % 8],
                    label=f"{name} [published elsewhere]", zorder=1)
    top = max((p["bpp"] for curve in curves.values() for p in curve if math.isfinite(p["bpp"])), default=0)
    if top > 0:
        ax.set_xlim(0, 1.1 * top)  # published curves may reach far higher rates than measured here
    ax.set_xlabel("rate (bpp: bits of the whole file per pixel)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _png_b64(array: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _crop_box(image: np.ndarray, side: int) -> tuple[int, int, int, int]:
    """The ``side``-px window with the most detail (grey-level variance), on a half-window grid."""
    h, w = image.shape[:2]
    sh, sw = min(side, h), min(side, w)
    grey = image.astype(np.float32).mean(axis=2)
    best, box = -1.0, (0, 0, sh, sw)
    for top in range(0, h - sh + 1, max(sh // 2, 1)):
        for left in range(0, w - sw + 1, max(sw // 2, 1)):
            v = float(grey[top:top + sh, left:left + sw].var())
            if v > best:
                best, box = v, (top, left, sh, sw)
    return box


def crop_comparisons(ev: Evaluation) -> list[dict]:
    """For each image whose decodings were kept: original, MAE at the middle λ, JPEG at the nearest bpp."""
    jpeg = next((c for c in CROP_JPEG if c in ev.labels), None)
    if MAE not in ev.labels or jpeg is None:
        return []
    out = []
    for image in ev.images:
        def kept(name: str) -> list[dict]:
            return sorted((p for p in ev.points if p["codec"] == name and p["image"] == image.name
                           and (name, p["param"], image.name) in ev.decoded), key=lambda p: p["param"])

        mae, jp = kept(MAE), kept(jpeg)
        if not mae or not jp:
            continue
        m = mae[len(mae) // 2]
        j = min(jp, key=lambda p: abs(p["bpp"] - m["bpp"]))
        top, left, sh, sw = _crop_box(image.array, CROP_SIDE)

        def crop(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a[top:top + sh, left:left + sw])

        out.append({
            "image": image.name, "box": [left, top, sw, sh],
            "tiles": [
                ("original", crop(image.array), ""),
                (ev.labels[MAE], crop(ev.decoded[(MAE, m["param"], image.name)]),
                 f"λ={m['param']:.4g}: {m['bpp']:.3f} bpp, {m['psnr']:.2f} dB"),
                (ev.labels[jpeg], crop(ev.decoded[(jpeg, j["param"], image.name)]),
                 f"quality {j['param']:g}: {j['bpp']:.3f} bpp, {j['psnr']:.2f} dB"),
            ],
        })
    return out


def _fmt(v, spec: str) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else seconds * 1e3


def _bd_table_html(rows: list[dict], labels: dict[str, str]) -> str:
    e = html.escape
    metric_names = dict(QUALITY_METRICS)
    parts = ["<table><tr><th>metric</th><th>anchor</th><th>test</th><th>BD-rate</th><th>BD-quality</th><th>note</th></tr>"]
    for row in rows:
        parts.append(
            f"<tr><td class=l>{e(metric_names[row['metric']])}</td><td class=l>{e(labels[row['anchor']])}</td>"
            f"<td class=l>{e(labels[row['test']])}</td><td>{_fmt(row['bd_rate'], '+.1f')} %</td>"
            f"<td>{_fmt(row['bd_quality'], '+.2f')} dB</td><td class=l>{e(row['note'])}</td></tr>")
    parts.append("</table>")
    return "\n".join(parts)


def _html(record: dict, plots: dict[str, bytes], crops: list[dict]) -> str:
    e = html.escape
    labels = {name: c["label"] for name, c in record["codecs"].items()}
    ck = record["checkpoint"]
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>pacp R-D report</title><style>",
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:1em 0;font-size:14px}td,th{border:1px solid #ccc;padding:3px 8px;"
        "text-align:right}th{background:#f3f3f3}td.l{text-align:left}figure{display:inline-block;margin:4px}"
        "figure img.crop{width:320px;image-rendering:pixelated}figcaption{font-size:12px;max-width:320px}"
        "pre{background:#f7f7f7;padding:8px;font-size:12px;overflow-x:auto}</style></head><body>",
        "<h1>Rate-distortion report</h1>",
        f"<p>{len(record['images'])} images from <code>{e(str(record['settings']['data']))}</code>; "
        f"created {e(record['created'])}."
        + (f" Model <code>{e(ck['model_id'])}</code> (file SHA-256 <code>{e(str(ck['sha256']))}</code>),"
           f" transforms in {e(ck['precision'])}." if ck else "")
        + " Every point comes from real encoded bytes and real decoded pixels; bpp counts the whole file.</p>",
    ]
    if record["reference"]:
        parts.append(f"<p>Dashed curves: published elsewhere, not measured here ({e(record['reference']['source'])}).</p>")
    for name, png in plots.items():
        parts.append(f"<img alt='{e(name)}' src='data:image/png;base64,{base64.b64encode(png).decode('ascii')}'>")
    parts.append("<h2>Bjøntegaard deltas</h2><p>BD-rate: mean bit-rate difference at equal quality "
                 "(negative = fewer bits than the anchor). BD-quality: mean quality difference at equal rate in dB "
                 "(positive = better). Piecewise cubic (pchip) fit over the overlapping range of the mean curves.</p>")
    measured = [row for row in record["bd"] if not row["published"]]
    published = [row for row in record["bd"] if row["published"]]
    parts.append(_bd_table_html(measured, labels))
    if published:
        parts.append("<h3>Against the published curves</h3><p>Each measured codec against each curve published "
                     "elsewhere (dashed in the plots; MS-SSIM in dB per published point). Where the curves overlap "
                     "on less than 75 % of the range they span together, the note says over which range the "
                     "delta is taken.</p>")
        parts.append(_bd_table_html(published, labels | {n: f"{n} [published]" for n in record["reference"]["curves"]}))
    parts.append("<h2>Mean R-D points</h2>")
    for name, c in record["codecs"].items():
        parts.append(f"<h3>{e(c['label'])}</h3><table><tr><th>{e(c['param'])}</th><th>bpp</th><th>PSNR (dB)</th>"
                     "<th>MS-SSIM</th><th>MS-SSIM (dB)</th><th>encode (ms)</th><th>decode (ms)</th></tr>")
        for m in c["mean"]:
            parts.append(
                f"<tr><td>{_fmt(m['param'], '.4g')}</td><td>{_fmt(m['bpp'], '.4f')}</td><td>{_fmt(m['psnr'], '.2f')}</td>"
                f"<td>{_fmt(m['ms_ssim'], '.4f')}</td><td>{_fmt(m['ms_ssim_db'], '.2f')}</td>"
                f"<td>{_fmt(_ms(m['encode_s']), '.1f')}</td><td>{_fmt(_ms(m['decode_s']), '.1f')}</td></tr>")
        parts.append("</table>")
    if crops:
        parts.append("<h2>Crops at similar rate</h2><p>Each row: the same window of the original, of the MAE at "
                     "its middle λ and of JPEG at the quality whose rate is nearest; shown at 2× without smoothing.</p>")
        for c in crops:
            left, top, w, h = c["box"]
            parts.append(f"<h3>{e(c['image'])} <small>({w}x{h} at x={left}, y={top})</small></h3><div>")
            for title, tile, caption in c["tiles"]:
                parts.append(f"<figure><img class=crop alt='{e(title)}' src='data:image/png;base64,{_png_b64(tile)}'>"
                             f"<figcaption><b>{e(title)}</b> {e(caption)}</figcaption></figure>")
            parts.append("</div>")
    notes = [(im["name"], n) for im in record["images"] for n in im["notes"]]
    if notes or record["skipped"]:
        parts.append("<h2>Notes</h2><ul>")
        parts += [f"<li>{e(name)}: {e(n)}</li>" for name, n in notes]
        parts += [f"<li>skipped {e(s['file'])}: {e(s['reason'])}</li>" for s in record["skipped"]]
        parts.append("</ul>")
    parts.append("<h2>Settings and software</h2><pre>"
                 + e(json.dumps({"settings": record["settings"], "software": record["software"],
                                 "checkpoint": record["checkpoint"]}, indent=1)) + "</pre></body></html>\n")
    return "\n".join(parts)


def write_outputs(out: Path, ev: Evaluation, curves: dict, bd: list[dict], settings: dict,
                  skipped: list[dict], codec: Codec | None, reference: dict | None) -> dict:
    """Writes the five report files into ``out`` (which must exist) and returns the rd.json record."""
    record = build_record(ev, curves, bd, settings, skipped, codec, reference)
    n = len(ev.images)
    plots = {
        "rd_psnr.png": _plot(curves, ev.labels, "psnr", "PSNR on RGB (dB)", reference, f"PSNR vs rate, mean of {n} images"),
        "rd_msssim.png": _plot(curves, ev.labels, "ms_ssim_db", "MS-SSIM (dB) = -10 log10(1 - MS-SSIM)", reference,
                               f"MS-SSIM vs rate, mean of {n} images"),
    }
    atomic_write_text(out / "rd.json", json.dumps(record, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / "rd.csv", _csv_text(ev, curves))
    for name, png in plots.items():
        atomic_write_bytes(out / name, png)
    atomic_write_text(out / "report.html", _html(record, plots, crop_comparisons(ev)))
    return record
