"""The V2V channel: 3GPP TR 37.885 highway line-of-sight path loss and the OFDM capacity of Sec. III-B.

* Path loss (TR 37.885, Table 6.2.1-1, highway LOS, d in m, f_c in GHz):
  PL = 32.4 + 20 log10(d) + 20 log10(f_c) dB, plus log-normal shadowing with
  std ``shadowing_std_dB`` (3 dB in TR 37.885), drawn once per vehicle pair so
  that the channel is reciprocal, h_ij = h_ji.
* Capacity of one of the K sub-channels (Sec. III-B):
  C_ij = (W/K) log2(1 + P_t h_ij / (N0 W/K)), with N0 = ``noise_psd_dBm_per_Hz``
  + ``interference_dB`` (the paper's noise levels) + the receiver noise figure.
* Link quality: the fraction of frames that arrive, 1 - PER(SNR) with a logistic
  frame-error curve PER = 1 / (1 + exp((SNR_dB - per_snr50_dB) / per_slope_dB)).
  This, times the share d_ij/A_i of the sender's data the link's rate carries,
  is the "link quality" that degrades the BEV a receiver gets
  (:mod:`pacp_optimizer.priority`).
"""

from __future__ import annotations

import numpy as np

from .scenario import ChannelConfig

MIN_DISTANCE_M = 3.0  # TR 37.885 applies the path-loss formula from 3 m


def path_loss_db(distance_m: np.ndarray, carrier_ghz: float) -> np.ndarray:
    """TR 37.885 highway LOS path loss in dB (no shadowing)."""
    d = np.maximum(np.asarray(distance_m, dtype=float), MIN_DISTANCE_M)
    return 32.4 + 20.0 * np.log10(d) + 20.0 * np.log10(carrier_ghz)


def shadowing_db(n: int, std_db: float, seed: int) -> np.ndarray:
    """(n, n) symmetric log-normal shadowing in dB, zero on the diagonal."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5AD0]))
    x = np.triu(rng.normal(0.0, std_db, size=(n, n)), 1)
    return x + x.T


def channel_gain_db(distance_m: np.ndarray, shadow_db: np.ndarray, ch: ChannelConfig) -> np.ndarray:
    """10 log10 h_ij: antenna gains minus path loss minus shadowing."""
    return 2 * ch.antenna_gain_dBi - path_loss_db(distance_m, ch.carrier_GHz) - shadow_db


def snr_db(gain_db: np.ndarray, bandwidth_hz: float | np.ndarray, ch: ChannelConfig) -> np.ndarray:
    """SNR in dB of a link of the given bandwidth: P_t h / (N0 B)."""
    noise_dbm = ch.noise_psd_dBm_per_Hz + ch.interference_dB + ch.noise_figure_dB + 10 * np.log10(bandwidth_hz)
    return 10 * np.log10(ch.tx_power_mW) + gain_db - noise_dbm


def capacity_mbps(snr: np.ndarray, bandwidth_hz: float | np.ndarray) -> np.ndarray:
    """Shannon capacity B log2(1 + SNR) in Mbit/s (``snr`` in dB)."""
    return np.asarray(bandwidth_hz) * np.log2(1.0 + 10.0 ** (np.asarray(snr) / 10.0)) / 1e6


def frame_success(snr: np.ndarray, ch: ChannelConfig) -> np.ndarray:
    """1 - PER: the fraction of frames that arrive at this SNR (dB)."""
    z = np.clip((np.asarray(snr) - ch.per_snr50_dB) / ch.per_slope_dB, -60.0, 60.0)
    return 1.0 / (1.0 + np.exp(-z))
