"""``pacp demo [--out DIR]``: the codec on the bundled sample images, beside JPEG, in well under a minute.

Compresses every image of the repository's ``samples/`` folder with the model
(default: the shipped one) at a few λ across its range, writes the decoded
images to ``DIR/decoded/``, prints mean bpp, PSNR and MS-SSIM (dB) per λ next
to JPEG at the quality of nearest mean bpp, and writes the evaluation report
(rd.json, rd.csv, rd_psnr.png, rd_msssim.png, report.html) of the samples into
DIR. The samples are dash-camera frames (480x270, Udacity, MIT) and CID22 crops
(320x320, Cloudinary, CC BY-SA 4.0).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..arguments import add_model_arguments, add_threads_argument
from ..table import table_row

#: λ values of the demo (log-spaced over the model's range; 4 is the fewest a BD fit takes here).
DEMO_LMBDAS = 4
DEMO_CODECS = ("mae", "jpeg")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="pacp-demo", help="output folder (default: ./pacp-demo)")
    add_model_arguments(p)
    add_threads_argument(p)


def run(args: argparse.Namespace) -> int:
    from pacp_codec.image import save_image

    from pacp_codec.runtime import torch_threads
    from pacp_eval.evaluate import MAE
    from pacp_eval.folder import evaluate_folder
    from pacp_samples import SAMPLES

    out = Path(args.out)
    with torch_threads(args.threads):
        ev, record = evaluate_folder(SAMPLES, out, checkpoint=args.checkpoint, precision=args.precision, codecs=list(DEMO_CODECS),
                                     n_lmbdas=DEMO_LMBDAS, keep_mae=True, report_non_images=False)
    decoded_dir = out / "decoded"
    decoded_dir.mkdir(exist_ok=True)
    for (name, lmbda, image), array in ev.decoded.items():
        if name == MAE:
            save_image(array, decoded_dir / f"{Path(image).stem}_lmbda{lmbda:.4g}.png")

    mae, jpeg = record["codecs"][MAE]["mean"], record["codecs"]["jpeg"]["mean"]
    widths = [8, 7, 7, 9, 6, 7, 7, 9]
    print(f"\n{len(ev.images)} sample images, mean per λ (MS-SSIM in dB = -10 log10(1 - MS-SSIM)); "
          "JPEG (Pillow, 4:2:0) at the quality of nearest mean bpp:")
    print(table_row(["MAE λ", "bpp", "PSNR", "MS-SSIM", "JPEG q", "bpp", "PSNR", "MS-SSIM"], widths))
    for m in mae:
        j = min(jpeg, key=lambda p: abs(p["bpp"] - m["bpp"]))

        def f(v, spec):
            return "n/a" if v is None else format(v, spec)

        print(table_row([f(m["param"], ".4g"), f(m["bpp"], ".3f"), f(m["psnr"], ".2f"), f(m["ms_ssim_db"], ".2f"),
                    f(j["param"], "g"), f(j["bpp"], ".3f"), f(j["psnr"], ".2f"), f(j["ms_ssim_db"], ".2f")], widths))
    for row in record["bd"]:
        if row["anchor"] == "jpeg" and row["test"] == MAE:
            rate = "n/a" if row["bd_rate"] is None else f"{row['bd_rate']:+.1f} %"
            print(f"BD-rate of the MAE vs JPEG ({row['metric']}): {rate}" + (f" ({row['note']})" if row["note"] else ""))
    print(f"decoded images in {decoded_dir}/; report in {out / 'report.html'} (also rd.json, rd.csv, rd_psnr.png, rd_msssim.png)")
    return 0
