# Every shipped file stamped with the shipped model's id, and the command that rebuilds it from its declared
# inputs (paths relative to the repository root). `pacp rebuild` runs the tables' commands (the context tables first; minutes);
# `pacp rebuild --measurements` the measurements' too (hours); `pacp rebuild --list` prints them all.
# Rebuild after a new model ships: tests/test_rebuild.py checks that every tracked file naming the
# model's id is declared here, and tests/test_optimizer_codec.py that the tables carry the shipped id.
tables:
  - out: pacp_codec/pretrained/mae_default_context.safetensors
    command: [pacp, context-fit, --data, ../shared/data/cid22/train]
  - out: pacp_codec/pretrained/mae_default_lut.json
    command: [pacp, lut, --data, ../shared/data/cid22/val, --out, pacp_codec/pretrained/mae_default_lut.json,
              --precision, fp32, --threads, "2"]
  - out: configs/scenarios/v2v_sidelink_lut.json
    command: [pacp, lut, --scenario, v2v_sidelink, --frames, ../shared/data/dashcam/solidWhiteRight.mp4,
              --count, "16", --trim, "1", --out, configs/scenarios/v2v_sidelink_lut.json, --precision, fp32,
              --threads, "1"]
measurements:
  - out: results/kodak/rd.json
    also: [results/kodak/report.html]
    command: [pacp, eval, --data, ../shared/data/kodak, --out, results/kodak,
              --reference, ../shared/reference/kodak_published_rd.json, --threads, "2"]
  - out: results/kodak/context_savings.json
    command: [python, scripts/context_savings.py, --data, ../shared/data/kodak, --json, results/kodak/context_savings.json]
  - out: results/kodak_context/rd.json
    also: [results/kodak_context/report.html]
    command: [pacp, eval, --data, ../shared/data/kodak, --out, results/kodak_context, --codecs, mae,
              --reference, ../shared/reference/kodak_published_rd.json, --threads, "2"]
  - out: results/cid22_val/rd.json
    also: [results/cid22_val/report.html]
    command: [pacp, eval, --data, ../shared/data/cid22/val, --out, results/cid22_val, --threads, "1"]
  - out: results/cid22_val_context/rd.json
    also: [results/cid22_val_context/report.html]
    command: [pacp, eval, --data, ../shared/data/cid22/val, --out, results/cid22_val_context, --codecs, mae,
              --threads, "1"]
  - out: runs/dash_val/solidWhiteRight_00200.png  # the frames the next entry measures (not tracked)
    command: [pacp, frames, ../shared/data/dashcam/solidWhiteRight.mp4, runs/dash_val, --start, "130", --step, "10",
              --count, "8"]
  - out: results/dashcam_frames/rd.json
    also: [results/dashcam_frames/report.html]
    command: [pacp, eval, --data, runs/dash_val, --out, results/dashcam_frames, --threads, "1"]
  - out: results/dashcam_frames_factorized/rd.json
    also: [results/dashcam_frames_factorized/report.html]
    command: [pacp, eval, --data, runs/dash_val, --out, results/dashcam_frames_factorized, --codecs, mae, --factorized,
              --threads, "1"]
  - out: results/rate_control_kodak.json
    command: [python, scripts/bench_rate_control.py, --data, ../shared/data/kodak, --json, results/rate_control_kodak.json]
  - out: results/rsu_dashcam/context_tables.json
    command: [python, scripts/rsu_context_tables.py]
  - out: results/rsu_dashcam/experiment.json
    also: [results/rsu_dashcam/all_600s/finetune.json]
    command: [python, scripts/rsu_experiment.py]
  - out: results/pipeline_dashcam/codecs_480x270/pipeline.json
    also: [results/pipeline_dashcam/codecs_480x270/pipeline.csv, results/pipeline_dashcam/codecs_480x270/pipeline.png]
    command: [pacp, pipeline, --scenario, results/pipeline_dashcam/v2v_sidelink_small.yaml, --frames,
              ../shared/data/dashcam/solidWhiteRight.mp4, --exact, --intervals, "10", --move,
              --codecs, mae,avif,webp,jpeg,jxl, --out, results/pipeline_dashcam/codecs_480x270]
