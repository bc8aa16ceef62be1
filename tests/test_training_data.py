"""Training data read from disk (pacp_training.data): sources, skipped files, crops decoded in workers,
exact resume with workers, memory that does not grow with the number of images."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from pacp_codec.errors import ConfigError
from pacp_codec.image import load_image
from pacp_training import data
from pacp_training.config import load_config
from pacp_training.data import MAX_NAMED, Batches, CropPlanner, CropReader, Plan, index_images
from pacp_training.frames import read_frames
from pacp_training.train import CHECKPOINT_NAME, Trainer

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "configs" / "smoke.yaml"


def write_png(path: Path, width: int, height: int, seed: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)).save(path)
    return path


def write_video(path: Path, width: int = 96, height: int = 80, frames: int = 12) -> Path:
    """An MPEG-4 part 2 video (P-frames: reading frame i seeks through the ones before)."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (width, height))
    base = np.random.default_rng(7).integers(0, 256, (height, width, 3), dtype=np.uint8)
    for i in range(frames):
        writer.write(np.roll(base, 5 * i, axis=1))
    writer.release()
    return path


def write_config(tmp_path: Path, train, **sections) -> Path:
    cfg = yaml.safe_load(SMOKE.read_text())
    cfg["data"].update(train=train, val="")
    for section, values in sections.items():
        cfg.setdefault(section, {}).update(values)
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture
def sources(tmp_path):
    """A folder of nested folders, a list file naming images elsewhere, a video."""
    tree = tmp_path / "tree"
    for k, rel in enumerate(["b/2.png", "a/x/1.png", "a/0.jpg", "c.PNG"]):
        write_png(tree / rel, 96 + 16 * k, 80, seed=k)
    elsewhere = tmp_path / "other"
    write_png(elsewhere / "p.png", 80, 96, seed=10)
    write_png(elsewhere / "deep" / "q.webp", 72, 64, seed=11)
    listing = tmp_path / "lists" / "train.txt"
    listing.parent.mkdir()
    listing.write_text("# training images\n../other/p.png\n\n  ../other/deep/q.webp  \n")
    return tree, listing, write_video(tmp_path / "clip.mp4")


def test_nested_folders_a_list_and_a_video_are_one_index_of_their_pixels(sources):
    tree, listing, video = sources
    index = index_images([tree, listing, video], min_side=64)
    labels = [index.label(i) for i in range(len(index))]
    assert labels[:6] == [str(tree / "c.PNG"), str(tree / "a/0.jpg"), str(tree / "a/x/1.png"), str(tree / "b/2.png"),
                          str(listing.parent / "../other/p.png"), str(listing.parent / "../other/deep/q.webp")]
    assert labels[6:] == [f"{video}#{f}" for f in range(12)]
    assert [index.size(i) for i in (0, 1, 4, 5, 6)] == [(80, 144), (80, 128), (96, 80), (64, 72), (80, 96)]
    for i in range(6):  # every image decodes to the file's pixels
        assert np.array_equal(index.read(i), load_image(index.path(i)))
    frames = read_frames(video, 0, 1, 12)  # as pacp finetune reads them
    for f in (0, 5, 11):
        assert np.array_equal(index.read(6 + f), frames[f])
    assert index.nbytes < 60 * len(index) + sum(len(label) for label in labels)


def test_the_crops_are_the_images_pixels_at_the_planned_places(sources):
    tree, listing, video = sources
    index = index_images([tree, listing, video], min_side=64)
    planner = CropPlanner(index, 64, torch.Generator().manual_seed(3), scale_min=1.0)
    plan = planner.plan(24)
    x = CropReader(index, 64)[plan]["x"]
    drawn = set(plan.samples[:, 0].tolist())
    assert drawn & {0, 1, 2, 3} and drawn & {4, 5} and drawn & set(range(6, 18))  # folder, list and video images
    for b, (i, top, left, flip, h, w) in enumerate(plan.samples):
        assert (h, w) == index.size(i)
        patch = torch.from_numpy(index.read(i)[top : top + 64, left : left + 64]).permute(2, 0, 1)
        assert torch.equal(x[b], patch.flip(-1) if flip else patch)
    assert plan.samples[:, 3].min() == 0 and plan.samples[:, 3].max() == 1


def test_scale_augmentation_down_scales_before_cropping(sources):
    tree, _, _ = sources
    index = index_images(tree, min_side=64)
    plan = CropPlanner(index, 64, torch.Generator().manual_seed(0), scale_min=0.5).plan(32)
    x = CropReader(index, 64)[plan]["x"]
    scales = [h / index.size(i)[0] for i, _, _, _, h, _ in plan.samples]
    assert min(scales) < 0.9 and max(scales) <= 1.0
    for b, (i, top, left, flip, h, w) in enumerate(plan.samples):
        full_h, full_w = index.size(i)
        assert 64 <= h <= full_h and 64 <= w <= full_w and abs(w / full_w - h / full_h) < 0.03
        scaled = np.asarray(Image.fromarray(index.read(i)).resize((w, h), Image.Resampling.BICUBIC))
        patch = torch.from_numpy(scaled[top : top + 64, left : left + 64].copy()).permute(2, 0, 1)
        assert torch.equal(x[b], patch.flip(-1) if flip else patch)


def test_bad_files_are_skipped_by_name_and_counted(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "data"
    write_png(folder / "good.png", 96, 96, seed=0)
    write_png(folder / "sub" / "small.png", 32, 48, seed=1)
    (folder / "sub" / "broken.jpg").write_text("not a jpeg")
    (folder / "notes.txt").write_text("a caption")
    (folder / "list.txt").write_text("good.png\nmissing.png\n")
    with pytest.warns(UserWarning) as caught:
        index = index_images([folder, folder / "list.txt"], min_side=64)
    messages = [str(w.message) for w in caught]
    assert [index.label(i) for i in range(len(index))] == [str(folder / "good.png")] * 2
    assert f"skipping {folder / 'sub/broken.jpg'}: not a readable image" in "\n".join(messages)
    assert f"skipping {folder / 'sub/small.png'}: 32x48, a side below the 64 px of the crop" in messages
    assert f"skipping {folder / 'missing.png'}: no such image file" in messages
    assert f"{folder}: 2 file(s) without an image suffix left out: list.txt, notes.txt" in messages

    with pytest.warns(UserWarning) as again:  # headers read by 2 processes, 2 files a task: the same
        monkeypatch.setattr(data, "PROBE_CHUNK", 2)
        parallel = index_images([folder, folder / "list.txt"], min_side=64, processes=2)
    assert [str(w.message) for w in again] == messages
    assert all(np.array_equal(getattr(parallel, k), getattr(index, k))
               for k in ("source", "offsets", "names", "frames", "heights", "widths"))

    many = tmp_path / "many"
    write_png(many / "ok.png", 64, 64, seed=2)
    for k in range(MAX_NAMED + 5):
        (many / f"bad{k:02d}.png").write_text("no")
    with pytest.warns(UserWarning) as caught:
        index_images(many, min_side=64)
    assert len(caught) == MAX_NAMED + 1 and str(caught[-1].message) == f"{many}: 25 files skipped in all, 5 more than named"

    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    shutil.copy(folder / "sub" / "broken.jpg", only_bad / "b.jpg")
    with pytest.raises(ConfigError, match=r"bad: no usable image \(.*64 px a side for the crop; 1 file\(s\) left out\)$"), \
            pytest.warns(UserWarning):
        index_images(only_bad, min_side=64)
    from pacp_cli.main import main

    cfg = write_config(tmp_path, str(only_bad), log={"out": str(tmp_path / "run")})
    assert main(["train", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "no usable image" in err and "Traceback" not in err
    assert main(["train", "--config", str(cfg), "--train-data", str(tmp_path / "nowhere")]) == 2
    assert f"training data {tmp_path / 'nowhere'} does not exist" in capsys.readouterr().err


def test_an_image_that_fails_to_decode_is_replaced_by_the_next_that_does(tmp_path):
    folder = tmp_path / "data"
    write_png(folder / "a.png", 96, 96, seed=0)
    data = write_png(folder / "b.png", 96, 96, seed=1).read_bytes()
    (folder / "b.png").write_bytes(data[: len(data) // 2])  # the header is whole, the pixels are not
    write_png(folder / "c.png", 80, 80, seed=2)
    index = index_images(folder, min_side=64)
    assert len(index) == 3
    plan = Plan(np.array([[1, 20, 30, 0, 96, 96]]), torch.zeros(1), torch.Generator().get_state())
    out = CropReader(index, 64)[plan]
    assert len(out["failed"]) == 1 and "b.png: not a readable image" in out["failed"][0]
    expected = torch.from_numpy(index.read(2)[16:80, 16:80]).permute(2, 0, 1)  # c.png, the position kept inside it
    assert torch.equal(out["x"][0], expected)
    batches = Batches(CropPlanner(index, 64, torch.Generator().manual_seed(0)), index, 8)
    with pytest.warns(UserWarning, match=r"b.png: not a readable image .*failed to decode; 1 image\(s\) so far"):
        for _ in range(4):  # 32 draws of 3 images: b.png among them
            batches.next()


def test_the_reader_keeps_the_images_it_decoded_last_within_its_budget(tmp_path):
    folder = tmp_path / "data"
    for k in range(4):
        write_png(folder / f"{k}.png", 64, 64, seed=k)
    index = index_images(folder)
    reads = []
    read = index.read
    index.read = lambda i: reads.append(i) or read(i)
    reader = CropReader(index, 64, cache_bytes=2 * 64 * 64 * 3)  # two images
    for i in (0, 1, 0, 2, 0, 1):
        assert np.array_equal(reader._read(i), read(i))
    assert reads == [0, 1, 2, 1] and list(reader.cache) == [0, 1] and reader.cached_bytes == 2 * 64 * 64 * 3


def test_workers_give_the_batches_of_one_process_and_a_run_resumes_exactly(tmp_path, sources):
    """With 2 workers, the crops, λ and weights of a run are those of the run without workers; killed after its
    step-4 checkpoint (with batches drawn ahead) and resumed with workers, it ends as the uninterrupted run."""
    tree, listing, video = sources

    def config(out):
        cfg = load_config(write_config(tmp_path, str(tree), log={"out": str(tmp_path / out), "ckpt_every": 4},
                                       optim={"max_steps": 8}))
        return cfg

    def recorded(trainer):
        record, step = [], trainer._train_step

        def recording(x, lmbda):
            record.append((x.clone(), lmbda.clone()))
            return step(x, lmbda)

        trainer._train_step = recording
        return record

    reference = Trainer(config("a"), workers=0)
    seen = recorded(reference)
    reference.run()
    streamed = Trainer(config("s"), workers=2)
    seen_streamed = recorded(streamed)
    streamed.run()
    assert all(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) for a, b in zip(seen, seen_streamed))
    for (name, a), (_, b) in zip(reference.model.state_dict().items(), streamed.model.state_dict().items()):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-8), name

    crashing = Trainer(config("b"), workers=2)
    step = crashing._train_step

    def crash_on_sixth(x, lmbda):
        if crashing.step == 5:
            raise KeyboardInterrupt
        return step(x, lmbda)

    crashing._train_step = crash_on_sixth
    with pytest.raises(KeyboardInterrupt):
        crashing.run()
    crashing.batches.close()
    resumed = Trainer(config("b"), resume=str(tmp_path / "b" / CHECKPOINT_NAME), workers=2)
    assert resumed.step == 4
    seen_resumed = recorded(resumed)
    resumed.run()
    assert len(seen_resumed) == 4
    assert all(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) for a, b in zip(seen[4:], seen_resumed))
    for (name, a), (_, b) in zip(reference.model.state_dict().items(), resumed.model.state_dict().items()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-7), name


def test_channels_last_computes_what_the_default_layout_does(tmp_path, sources):
    """The GPU's layout (crops and weights channels-last): the same reconstruction and rate of the step's
    crops (rounded latent; the training noise is drawn in the tensor's memory order, so it differs)."""
    tree, _, _ = sources
    cfg = load_config(write_config(tmp_path, str(tree), log={"out": str(tmp_path / "run")}))
    outputs = []
    for channels_last in (False, True):
        trainer = Trainer(cfg, workers=0)
        if channels_last:
            trainer.channels_last = True
            trainer.model.to(memory_format=torch.channels_last)
        x, lmbda = trainer._next_batch()
        assert x.is_contiguous(memory_format=torch.channels_last) == channels_last
        trainer.model.eval()
        with torch.no_grad():
            out = trainer.training_pass(x, lmbda)
        outputs.append((out["x_hat"], out["likelihoods"]["y"]))
        trainer.model.train()
        assert np.isfinite(trainer._train_step(x, lmbda)["loss"])
    assert torch.allclose(outputs[0][0], outputs[1][0], atol=1e-6)
    assert torch.allclose(outputs[0][1], outputs[1][1], rtol=1e-5)


#: Run in a fresh process: the peak RSS in MB (VmHWM; ru_maxrss would carry the forking process's over exec)
#: of setting up and training 3 steps on a folder, or (argument "all") of decoding its images into memory
#: as the validation set is.
PEAK_RSS = """
import sys
from pacp_training import data
from pacp_training.config import load_config
from pacp_training.data import load_image_tensors
from pacp_training.train import Trainer
if sys.argv[2] == "all":
    images = load_image_tensors(sys.argv[3])
else:
    Trainer(load_config(sys.argv[1]), workers=0, cache_mb=16).run()
print(next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM")) / 1024)
"""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads Linux's /proc/self/status")
def test_memory_does_not_grow_with_the_number_of_images(tmp_path):
    """The peak RSS of training on 120 images of 512x512 is that of 12, within the 16 MB of decoded images the
    reader keeps and 25 MB (108 more decoded images would be 85 MB more), as the same measure shows by
    decoding them all."""
    one = tmp_path / "one.jpg"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)).save(one, quality=90)
    peaks = {}
    for n, what in ((12, "train"), (120, "train"), (12, "all"), (120, "all")):
        folder = tmp_path / f"n{n}"
        if not folder.is_dir():
            folder.mkdir()
            for k in range(n):
                shutil.copy(one, folder / f"{k:04d}.jpg")
        cfg = write_config(tmp_path, str(folder), log={"out": str(tmp_path / f"run{n}"), "val_every": 100},
                           optim={"max_steps": 3})
        proc = subprocess.run([sys.executable, "-c", PEAK_RSS, str(cfg), what, str(folder)], capture_output=True,
                              text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
        assert proc.returncode == 0, proc.stderr[-2000:]
        peaks[n, what] = float(proc.stdout.split()[-1])
    assert abs(peaks[120, "train"] - peaks[12, "train"]) < 16 + 25, peaks
    assert peaks[120, "all"] - peaks[12, "all"] > 60, peaks  # the measure sees images held in memory


def test_several_sources_in_a_config_and_on_the_command_line(tmp_path, sources, capsys):
    """data.train may list sources, each resolved against the config's folder; --train-data takes several."""
    from pacp_cli.main import main

    tree, listing, video = sources
    cfg_path = write_config(tmp_path, ["tree", "lists/train.txt"], log={"out": str(tmp_path / "run")},
                            data={"scale_min": 0.5}, optim={"rate_ramp": [2, 6], "max_steps": 8})
    cfg = load_config(cfg_path)
    assert cfg.data.train == [str(tree), str(listing)]
    trainer = Trainer(cfg, workers=0)
    assert len(trainer.train_images) == 6 and trainer.batches.planner.scale_min == 0.5
    shares = []
    for step in (0, 2, 4, 6):
        trainer.step = step
        shares.append(None if trainer._rate_grad() is None else trainer._rate_grad().unique().tolist())
    assert shares == [[0.0], [0.0], [0.5], None]  # every channel's rate gradient ramped in over [2, 6]
    assert main(["train", "--config", str(cfg_path), "--train-data", str(video), str(listing), "--print-config"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["data"]["train"] == [str(video), str(listing)] and printed["data"]["scale_min"] == 0.5
    from pacp_cli.commands.train import worker_arguments
    from pacp_cli.main import build_parser

    args = build_parser().parse_args(["train", "--config", "c.yaml", "--train-data", "a", "b", "--workers", "2", "--nproc", "2"])
    assert worker_arguments(args) == ["--config", "c.yaml", "--train-data", "a", "b", "--workers", "2"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="a machine without a GPU")
def test_device_and_workers_errors_are_one_line(tmp_path, capsys):
    from pacp_cli.main import main

    cfg = str(write_config(tmp_path, str(REPO / "samples"), log={"out": str(tmp_path / "run")}))
    for flags, message in ((["--device", "cuda"], "--device cuda: PyTorch sees no CUDA GPU here"),
                           (["--workers", "-1"], "--workers must be 0 or more, got -1"),
                           (["--cache-mb", "-5"], "--cache-mb must be 0 or more, got -5.0")):
        assert main(["train", "--config", cfg, *flags]) == 2
        err = capsys.readouterr().err
        assert err.strip().endswith(message) and err.count("error:") == 1 and "Traceback" not in err
