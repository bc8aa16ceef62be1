"""Scenario files: every parameter of the system model, with its unit in its key.

A scenario is a YAML file (see ``configs/scenarios/``) with the sections below.
The loader checks it completely before any work starts (each section is a pydantic model,
:mod:`pacp_codec.schema`; the file is parsed by :func:`pacp_codec.yamlio.load_yaml`): every key must be
present (there are no silent defaults, so every unit is written down), unknown
keys are refused, and a scenario whose constraints cannot hold even before any
link is established is rejected with a message that names the constraint (by
its equation number in the paper) and the numbers.

Units interpretation
--------------------
The paper's parameter table (Sec. VI-B, "Simulation Parameters") cannot be
read literally: with F_j = 1-3 GHz and β = 100 cycles/bit, F_j/β = 10-30 Mbit/s,
below A_j = 40 Mbit/s, so constraint (7), A_j + Σ_i r_ij s_ij d_ij ≤ F_j/β, is
violated by every receiver before it receives anything. Every printed number is
kept; what the table leaves out, two multipliers, is supplied, each a key of its
own in the scenario file:

* **A_j = 40 Mbit per frame**, at ``frames_per_s`` = 10 frames/s: A_j = 400 Mbit/s.
  One frame of the OPV2V set-up the paper simulates is four 800 × 600 RGB
  camera images, 46 Mbit raw, so "40 Mbits" is a frame; OPV2V and CARLA run at
  10 Hz, and the paper's latency budget is 100 ms. (Read per second instead,
  A_j = 40 Mbit/s would load a 50 MHz sub-channel, 150-700 Mbit/s inside 150 m,
  to at most a quarter of its capacity, and no channel parameter, power,
  bandwidth or noise, could change any allocation.)
* **F_j = 1-3 GHz per core, ``cpu_cores`` = 64 cores**, β = 100 cycles/bit as
  printed: F_j/β = 640-1920 Mbit/s. The headroom φ_j = F_j/β - A_j is then
  240-1520 Mbit/s, one to ten links of ρ_ij A_i = 147-380 Mbit/s, so (7) binds
  for slow receivers and is slack for fast ones. With ``cpu_cores: 1`` and
  ``frames_per_s: 1`` the file is the table as printed, and the loader rejects
  it naming constraint (7).
* **Time base.** Rates (A_j, d_ij, u_ij = r_ij d_ij, C_ij, F_j/β) are in Mbit/s.
  Energies are per decision period of ``energy.period_s`` = 1 s, so the energy
  threshold E^T_j in J per period is numerically a power budget in W: the
  table's "Power threshold 1 kW" is E^T_j = 1000 J per period, the text's
  "typical constraint of 10 W" (energy sweep) is 10 J per period. τ^t and τ^c
  (transmission and processing time in the period) are 1 s.
* **ε_j** is not given in the paper; the files choose ε_j = 0.01 J/Mbit
  (10 nJ/bit), so E^c_j = ε τ^c (A_j + Σ u) is 4 J for the local data plus
  1.5-3.8 J per link: at the table's 1 kW constraint (9) is slack, around the
  text's 10 W it binds. E^t_ij = τ^t P_t = 8 mJ per link.
* **ω1 = 1e-2 per Mbit/s and ω2 = 1e-3 per m²** (the coverage term I(S_i),
  Eq. (12), is an area in m²).
* **Channel**: the paper's capacity formula with N0 = -174 dBm/Hz plus the
  interference level of the noise experiment (0, 4, 8 dB), and from 3GPP
  TR 37.885 (the highway line-of-sight path loss at 5.9 GHz with 3 dB
  log-normal shadowing) a 9 dB receiver noise figure and 3 dBi antennas.

Two readings of the compression ratio
-------------------------------------
r is compressed bits / raw bits of the sender's 8-bit RGB camera data in both
(for the codec r = bpp / 24), and A_i is raw camera data per second. The
section ``compression`` says which bounds apply (``ratios``):

* ``ratios: paper`` (the paper-reproduction scenarios): r_min and r_max are
  keys of the file (the paper's (0.3, 0.95), a property of the paper's
  abstract codec), and (5) is r e^{L} ≥ η as printed.
* ``ratios: codec`` (codec-coupled scenarios): r_min and r_max are the ratio
  range of the codec's λ table ``table`` (a path, relative to the scenario
  file, or ``shipped`` for the shipped model's table; ``pacp optimize/pipeline
  --lut`` overrides it), so that every ratio the optimiser decides is one the
  codec produces; the keys r_min and r_max are refused. (5) is read relative to
  the codec's top ratio, r ≥ η r_max e^{-L}.

The sender's data is either ``compute.local_data_Mbit_per_frame`` (an abstract
amount, the paper's "40 Mbits") or a ``cameras`` section (count, width_px,
height_px), from which A_i = count · width · height · 24 bit · frames_per_s
follows; never both. Codec-coupled scenarios need ``cameras``: the pipeline
codes frames of that size.
"""

from __future__ import annotations

import math
from importlib.resources import files
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, Field

from pacp_codec.errors import ConfigError
from pacp_codec.lambda_table import RAW_BITS_PER_PIXEL, SHIPPED_TABLE, LambdaTable, LutError
from pacp_codec.schema import STRICT, Real, Whole, excerpt, validate
from pacp_codec.yamlio import load_yaml


class ScenarioError(ConfigError):
    """A scenario file is malformed, or its constraints cannot be met."""


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped as package data (``pacp_configs/scenarios/NAME.yaml``)."""
    return sorted(p.stem for p in (Path(str(files("pacp_configs"))) / "scenarios").glob("*.yaml"))


def scenario_path(name: str) -> Path:
    """A scenario file: ``name`` itself when it names a file or ends in .yaml/.yml, else the shipped scenario
    ``name`` (``small``, ``paper_default``, ...: package data ``pacp_configs/scenarios/NAME.yaml``)."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    shipped = Path(str(files("pacp_configs"))) / "scenarios" / f"{name}.yaml"
    if not shipped.is_file():
        raise ConfigError(f"no scenario file {name!r} and no shipped scenario of that name "
                          f"(shipped: {', '.join(shipped_scenarios())})")
    return shipped


def _f(unit: str, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False, doc: str = ""):
    """A required field with its unit and admissible range: ``lo`` ≤ value (``open_lo``: <) ≤ ``hi``."""
    limits = {} if lo is None else {"gt": lo} if open_lo else {"ge": lo}
    return Field(le=hi, description=doc or None, json_schema_extra={"unit": unit}, **limits)


def _pair(value):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"must be a [min, max] pair, got {excerpt(value)}")
    return tuple(value)


def _ordered(pair: tuple[float, float]) -> tuple[float, float]:
    if pair[0] > pair[1]:
        raise ValueError(f"= [{pair[0]:g}, {pair[1]:g}]: min is above max")
    return pair


def _range(lo: float, *, open_lo: bool = False):
    """A [min, max] pair of numbers, each ≥ ``lo`` (``open_lo``: > ``lo``), min ≤ max."""
    item = Annotated[Real, Field(**({"gt": lo} if open_lo else {"ge": lo}))]
    return Annotated[tuple[item, item], BeforeValidator(_pair), AfterValidator(_ordered)]


class RoadConfig(BaseModel):
    """The highway: ``lanes_per_direction`` lanes each way, a shoulder each side."""

    model_config = STRICT
    length_m: Real = _f("m", 0, open_lo=True, doc="road length; the 'range' sweep varies it")
    lanes_per_direction: Whole = _f("1", 1, 8)
    lane_width_m: Real = _f("m", 0, open_lo=True)
    shoulder_width_m: Real = _f("m", 0)


class TrafficConfig(BaseModel):
    """What the scenario generator places on the road."""

    model_config = STRICT
    vehicles: Whole = _f("1", 1, doc="N, the connected vehicles")
    speed_kmh: _range(0) = _f("km/h", doc="[min, max] speed, uniform")
    parked_cars: Whole = _f("1", 0)
    pedestrians: Whole = _f("1", 0)
    vehicle_length_m: Real = _f("m", 0, open_lo=True)
    vehicle_width_m: Real = _f("m", 0, open_lo=True)
    pedestrian_size_m: Real = _f("m", 0, open_lo=True)
    min_gap_m: Real = _f("m", 0, doc="minimum bumper-to-bumper gap in a lane")


class SensingConfig(BaseModel):
    """Each vehicle's perception: range, raster, and how noise grows with distance."""

    model_config = STRICT
    range_m: Real = _f("m", 0, open_lo=True)
    resolution_m_per_px: Real = _f("m/px", 0, open_lo=True)
    noise_std_m: Real = _f("m", 0, doc="position noise (std) of an object at 0 m")
    noise_growth_m_per_m: Real = _f("m/m", 0, doc="added std per metre of distance")
    heading_noise_rad: Real = _f("rad", 0)
    min_visible_fraction: Real = _f("1", 0, 1, open_lo=True, doc="of an object's 5 sample points")


class ChannelConfig(BaseModel):
    """OFDM V2V channel (Sec. III-B) with the 3GPP TR 37.885 highway LOS path loss."""

    model_config = STRICT
    carrier_GHz: Real = _f("GHz", 0, open_lo=True)
    bandwidth_MHz: Real = _f("MHz", 0, open_lo=True, doc="W")
    subchannels: Whole = _f("1", 1, doc="K, for the whole network, Eq. (2)")
    tx_power_mW: Real = _f("mW", 0, open_lo=True, doc="P_t")
    noise_psd_dBm_per_Hz: Real = _f("dBm/Hz", doc="N0")
    interference_dB: Real = _f("dB", doc="added to N0 (paper: 0, 4, 8 dB)")
    noise_figure_dB: Real = _f("dB", 0)
    antenna_gain_dBi: Real = _f("dBi", doc="at each end")
    shadowing_std_dB: Real = _f("dB", 0)
    comm_range_m: Real = _f("m", 0, open_lo=True, doc="links only inside it; normalises L_ij")
    per_snr50_dB: Real = _f("dB", doc="SNR at which half of the frames are lost")
    per_slope_dB: Real = _f("dB", 0, open_lo=True, doc="width of the frame-loss curve")


class CameraConfig(BaseModel):
    """The sender's cameras: A_i = count · width · height · 24 bit per frame (8-bit RGB) at ``frames_per_s``."""

    model_config = STRICT
    count: Whole = _f("cameras", 1, 16)
    width_px: Whole = _f("px", 16, 8192)
    height_px: Whole = _f("px", 16, 8192)

    @property
    def frame_Mbit(self) -> float:
        """Raw bits of one frame interval of every camera, in Mbit."""
        return self.count * self.width_px * self.height_px * RAW_BITS_PER_PIXEL / 1e6


class ComputeConfig(BaseModel):
    """Constraint (7): A_j + Σ_i u_ij ≤ F_j/β."""

    model_config = STRICT
    local_data_Mbit_per_frame: Real = _f("Mbit/frame", 0, open_lo=True, doc="A_j per frame (or a cameras section)")
    frames_per_s: Real = _f("frames/s", 0, open_lo=True)
    cpu_GHz: _range(0, open_lo=True) = _f("GHz", doc="[min, max] clock of F_j per core, uniform")
    cpu_cores: Whole = _f("cores", 1)
    beta_cycles_per_bit: Real = _f("cycles/bit", 0, open_lo=True, doc="β")

    @property
    def A_Mbit_per_s(self) -> float:
        """A_j in Mbit/s."""
        return self.local_data_Mbit_per_frame * self.frames_per_s

    def f_over_beta(self, cpu_ghz):
        """F_j/β in Mbit/s for cores clocked at ``cpu_ghz`` GHz."""
        return self.cpu_cores * cpu_ghz * 1e3 / self.beta_cycles_per_bit


class EnergyConfig(BaseModel):
    """Constraints (6), (8), (9): transmission and computation energy per period."""

    model_config = STRICT
    threshold_J: Real = _f("J per period", 0, open_lo=True, doc="E^T_j")
    period_s: Real = _f("s", 0, open_lo=True)
    eps_J_per_Mbit: Real = _f("J/Mbit", 0, open_lo=True, doc="ε_j")
    tau_c_s: Real = _f("s", 0, open_lo=True, doc="τ^c_j")
    tau_t_s: Real = _f("s", 0, doc="τ^t_j")


#: The two readings of the ratio bounds (see the module docstring).
RATIO_READINGS = ("paper", "codec")
#: The keys of ``compression`` that say how it is read, and what a codec-coupled one takes from its λ table.
READING_KEYS = ("ratios", "table")
TABLE_KEYS = ("r_min", "r_max")


class CompressionConfig(BaseModel):
    """Constraints (4) and (5) on the ratio r_ij (compressed size / raw size), in one of two readings.

    ``ratios`` is "paper" (r_min, r_max from the file; (5): r e^{L} ≥ η) or
    "codec" (r_min, r_max the ratio range of the λ table ``table``, a resolved path, measured with the
    model ``table_model_id``; (5): r ≥ η r_max e^{-L}).
    """

    model_config = STRICT
    r_min: Real = _f("1", 0, 1, open_lo=True)
    r_max: Real = _f("1", 0, 1, open_lo=True)
    eta: Real = _f("1", 0, 1, open_lo=True, doc="η in (5): r e^{L} ≥ η (paper), r ≥ η r_max e^{-L} (codec)")
    blur_m: Real = _f("m", 0, doc="BEV blur std of the codec at r = r_max / 2: blur_m·(r_max/r - 1)")
    ratios: Literal["paper", "codec"] = "paper"
    table: str | None = None
    table_model_id: str | None = None

    @property
    def eta_scale(self) -> float:
        """What η multiplies in (5): 1 (paper) or the codec's top ratio r_max (codec)."""
        return self.r_max if self.ratios == "codec" else 1.0


class UtilityConfig(BaseModel):
    """The weights of Eq. (13)."""

    model_config = STRICT
    omega1_per_Mbit_per_s: Real = _f("1/(Mbit/s)", 0)
    omega2_per_m2: Real = _f("1/m^2", 0)


class SolverConfig(BaseModel):
    """Algorithm 2's controls."""

    model_config = STRICT
    priority_gate: Real = _f("1", 0, 1, doc="links with P_ij below it are never established")
    eps_P: Real = _f("1", 0, open_lo=True, doc="re-initialisation threshold ε_P on max |ΔP|")
    max_iterations: Whole = _f("1", 1)
    max_reinitialisations: Whole = _f("1", 0)
    convergence_tol: Real = _f("1", 0, doc="max |ΔP| that counts as converged")


class ScenarioFile(BaseModel):
    """What a scenario file holds: its name and seed, the sender's cameras (optional) and every section."""

    model_config = STRICT
    name: str = Field(min_length=1)
    seed: Whole = Field(ge=0)
    cameras: CameraConfig | None = None
    road: RoadConfig
    traffic: TrafficConfig
    sensing: SensingConfig
    channel: ChannelConfig
    compute: ComputeConfig
    energy: EnergyConfig
    compression: CompressionConfig
    utility: UtilityConfig
    solver: SolverConfig


SECTIONS = tuple(name for name in ScenarioFile.model_fields if name not in ("name", "seed", "cameras"))


class Scenario(ScenarioFile):
    """A complete, checked scenario (see the module docstring for the units) and the file it came from."""

    source: str = ""

    @property
    def A_Mbit_per_s(self) -> float:
        """A_i, the sender's raw data rate (Mbit/s)."""
        return self.compute.A_Mbit_per_s

    @property
    def frame_interval_s(self) -> float:
        """T = 1 / frames_per_s."""
        return 1.0 / self.compute.frames_per_s

    def replace(self, **changes: float | int) -> "Scenario":
        """A copy with ``section__key=value`` changes (``seed=...`` at top level), checked like a loaded file.

        A codec-coupled scenario keeps its (resolved) λ table."""
        data = self.to_dict()
        for path, value in changes.items():
            sec, _, key = path.partition("__")
            if not key:
                data[sec] = value
            elif sec not in data or not isinstance(data[sec], dict) or key not in data[sec]:
                raise ScenarioError(f"{self.source or self.name}: no key {sec}.{key}")
            else:
                data[sec][key] = value
        return scenario_from_dict(data, self.source or self.name)

    def to_dict(self) -> dict:
        """The scenario as the nested dict a YAML file would hold (β in cycles/bit; a codec scenario's
        table as its resolved path, its r_min and r_max left to the table)."""
        out = self.model_dump(exclude={"source", "cameras"} | ({"cameras"} if self.cameras is None else set()))
        out = {k: ({n: list(v) if isinstance(v, tuple) else v for n, v in sec.items()} if isinstance(sec, dict) else sec)
               for k, sec in out.items()}
        cm = out["compression"]
        del cm["table_model_id"]
        if self.compression.ratios == "codec":
            del cm["r_min"], cm["r_max"]
        else:
            del cm["table"]
        if self.cameras is not None:
            out["cameras"] = self.cameras.model_dump()
            del out["compute"]["local_data_Mbit_per_frame"]
        return out


def resolve_table(value, where: str, base_dir: Path) -> LambdaTable:
    """The λ table a codec-coupled scenario names: ``shipped`` (the shipped model's) or a path (relative to ``base_dir``)."""
    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{where} must be a path to a λ table or 'shipped', got {excerpt(value)}")
    path = SHIPPED_TABLE if value == "shipped" else Path(value)
    if not path.is_absolute():
        path = base_dir / path
    try:
        return LambdaTable.load(path)
    except LutError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _compression(raw: dict, source: str, base_dir: Path) -> dict:
    """The ``compression`` mapping in either reading, with a codec-coupled one's r_min, r_max and table filled in
    from its λ table; what the reading forbids or needs is refused here, the rest by :class:`CompressionConfig`."""
    ratios = raw.get("ratios")
    if ratios not in RATIO_READINGS or "table_model_id" in raw:
        got = ("gives table_model_id (the λ table's own)" if ratios in RATIO_READINGS else
               "is missing" if "ratios" not in raw else f"is {excerpt(ratios)}")
        raise ScenarioError(f"{source}: compression.ratios {got}: paper (r_min, r_max from this file, the paper's "
                            "reading) or codec (r_min, r_max from the codec's λ table, compression.table)")
    if ratios == "paper":
        if "table" in raw:
            raise ScenarioError(f"{source}: compression.table goes with ratios: codec (this scenario reads ratios the "
                                "paper's way)")
        return raw
    if "table" not in raw:
        raise ScenarioError(f"{source}: compression.table is missing: ratios: codec takes r_min and r_max from a λ "
                            "table (a path, relative to the scenario file, or 'shipped')")
    for key in TABLE_KEYS:
        if key in raw:
            raise ScenarioError(f"{source}: compression.{key} must not be given: ratios: codec takes it from the λ table")
    table = resolve_table(raw["table"], f"{source}: compression.table", base_dir)
    lo, hi = table.ratio_range
    return {**raw, "r_min": lo, "r_max": hi, "table": str(Path(table.info["path"]).resolve()),
            "table_model_id": table.model_id}


def _cameras_supply(data: dict, source: str) -> dict:
    """``data`` with ``compute.local_data_Mbit_per_frame`` from a valid ``cameras`` section (which the file must
    then not give); unchanged when the cameras are invalid (:class:`Scenario` reports them)."""
    compute = data.get("compute")
    if not isinstance(compute, dict) or not isinstance(data.get("cameras"), dict):
        return data
    try:
        cams = CameraConfig.model_validate(data["cameras"])
    except ValueError:
        return data
    if "local_data_Mbit_per_frame" in compute:
        raise ScenarioError(f"{source}: compute.local_data_Mbit_per_frame must not be given: it follows from the "
                            f"cameras section ({cams.count} × {cams.width_px} × {cams.height_px} px × 24 bit = "
                            f"{cams.frame_Mbit:g} Mbit per frame)")
    return {**data, "compute": {**compute, "local_data_Mbit_per_frame": cams.frame_Mbit}}


def scenario_from_dict(data, source: str = "<dict>", base_dir: Path | None = None, table: str | Path | None = None) -> Scenario:
    """Builds and checks a :class:`Scenario` from the parsed YAML mapping.

    ``base_dir`` is where a relative ``compression.table`` is looked up (default: the working folder);
    ``table`` replaces a codec-coupled scenario's table (``--lut``) and is ignored by a paper-reading one.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario file must be a mapping with sections {', '.join(SECTIONS)}")
    base_dir = Path.cwd() if base_dir is None else base_dir
    compression = data.get("compression")
    if isinstance(compression, dict):
        if compression.get("ratios") == "codec" and "cameras" not in data:
            raise ScenarioError(f"{source}: ratios: codec needs a cameras section (count, width_px, height_px): the "
                                "codec's ratio is that of 8-bit RGB camera frames, and the pipeline codes frames of that size")
        if table is not None and compression.get("ratios") == "codec":
            compression, base_dir = {**compression, "table": str(table)}, Path.cwd()
        data = {**data, "compression": _compression(compression, source, base_dir)}
    data = _cameras_supply(data, source)
    scn = validate(ScenarioFile, data, source, ScenarioError, root="section")
    scn = Scenario(**dict(scn), source=source)
    check_feasible(scn)
    return scn


def scenario_cameras(path: str | Path) -> CameraConfig:
    """The ``cameras`` section of the scenario file ``path``, checked, without the rest (its λ table may not exist
    yet: ``pacp lut --scenario`` builds it from these cameras); :class:`ScenarioError` when there is none."""
    data = load_yaml(path, "scenario", ScenarioError)
    if not isinstance(data, dict) or "cameras" not in data:
        raise ScenarioError(f"{path}: no cameras section (count, width_px, height_px)")
    return validate(CameraConfig, data["cameras"], f"{path}: cameras", ScenarioError)


def load_scenario(path: str | Path, table: str | Path | None = None) -> Scenario:
    """Reads and checks a scenario YAML file; raises :class:`ScenarioError` on any problem.

    ``table`` (``--lut``) replaces a codec-coupled scenario's λ table; a relative
    ``compression.table`` in the file is looked up beside the file."""
    path = Path(path)
    data = load_yaml(path, "scenario", ScenarioError)
    return scenario_from_dict(data, str(path), base_dir=path.resolve().parent, table=table)


#: Most raster cells a scenario may need (every vehicle's BEV and the road's coverage grid): about 300 MB.
MAX_RASTER_CELLS = 1 << 25


def _check_rasters(scn: Scenario, where: str) -> None:
    """Rejects a scenario whose rasters (:mod:`pacp_optimizer.perception`) would not fit in memory, before any is
    allocated: a fine resolution over a long road asks for gigabytes."""
    res, rd = scn.sensing.resolution_m_per_px, scn.road
    side = round(2 * scn.sensing.range_m / res)
    half_width = rd.lanes_per_direction * rd.lane_width_m + rd.shoulder_width_m
    cells = scn.traffic.vehicles * side**2 + round(2 * half_width / res) * math.ceil(rd.length_m / res)
    if cells > MAX_RASTER_CELLS:
        raise ScenarioError(
            f"{where}: sensing.resolution_m_per_px = {res:g} m/px makes rasters of {cells:,.0f} cells ({side} px a side "
            f"for each of {scn.traffic.vehicles} vehicles, and the road's grid), more than the {MAX_RASTER_CELLS:,} "
            "accepted: coarsen the resolution")


def check_feasible(scn: Scenario) -> None:
    """Rejects a scenario whose constraints fail before any link exists, naming the numbers.

    Checks, for the worst vehicle the generator can draw: constraint (7) with no
    received data (A_j ≤ F_j/β at the slowest CPU), constraint (9) with no link
    (ε_j τ^c_j A_j ≤ E^T_j), that constraints (4) and (5) leave some ratio
    (r_min ≤ r_max), that the times fit in the period, and that the road can
    hold the traffic.
    """
    where = scn.source or scn.name
    cmp, en, cm, rd, tr = scn.compute, scn.energy, scn.compression, scn.road, scn.traffic
    f_lo = cmp.cpu_GHz[0]
    fb = cmp.f_over_beta(f_lo)
    a = cmp.A_Mbit_per_s
    if a > fb:
        raise ScenarioError(
            f"{where}: compute constraint (7) fails before any link: A_j = {cmp.local_data_Mbit_per_frame:g} Mbit/frame "
            f"× {cmp.frames_per_s:g} frames/s = {a:g} Mbit/s > F_j/β = {fb:g} Mbit/s "
            f"({cmp.cpu_cores} core(s) at F_j = {f_lo:g} GHz, β = {cmp.beta_cycles_per_bit:g} cycles/bit)"
        )
    e_local = en.eps_J_per_Mbit * en.tau_c_s * a
    if e_local > en.threshold_J:
        raise ScenarioError(
            f"{where}: energy constraint (9) fails before any link: E^c_j = ε·τ^c·A_j = {en.eps_J_per_Mbit:g} J/Mbit "
            f"× {en.tau_c_s:g} s × {a:g} Mbit/s = {e_local:g} J > E^T_j = {en.threshold_J:g} J"
        )
    if cm.r_min > cm.r_max:
        raise ScenarioError(f"{where}: compression-ratio constraint (4) is empty: r_min = {cm.r_min:g} > r_max = {cm.r_max:g}")
    if cm.ratios == "codec" and scn.cameras is None:
        raise ScenarioError(f"{where}: ratios: codec needs a cameras section (count, width_px, height_px): the codec's "
                            "ratio is that of 8-bit RGB camera frames, and the pipeline codes frames of that size")
    for name in ("tau_c_s", "tau_t_s"):
        if getattr(en, name) > en.period_s:
            raise ScenarioError(f"{where}: energy.{name} = {getattr(en, name):g} s is longer than the period {en.period_s:g} s")
    slot = tr.vehicle_length_m + 2 * tr.min_gap_m
    lanes = 2 * rd.lanes_per_direction
    slots = lanes * int(rd.length_m // slot)
    if tr.vehicles > slots:
        raise ScenarioError(
            f"{where}: {tr.vehicles} vehicles do not fit on {lanes} lanes of {rd.length_m:g} m "
            f"({slots} slots of {slot:g} m = vehicle length + 2 × min gap)"
        )
    _check_rasters(scn, where)
    shoulder_slots = 2 * int(rd.length_m // slot)
    if tr.parked_cars > shoulder_slots:
        raise ScenarioError(f"{where}: {tr.parked_cars} parked cars do not fit on the shoulders ({shoulder_slots} slots)")
    if tr.parked_cars and rd.shoulder_width_m < tr.vehicle_width_m:
        raise ScenarioError(
            f"{where}: parked cars ({tr.vehicle_width_m:g} m wide) need a shoulder at least that wide "
            f"(road.shoulder_width_m = {rd.shoulder_width_m:g} m)"
        )
    if tr.pedestrians and rd.shoulder_width_m < tr.pedestrian_size_m:
        raise ScenarioError(f"{where}: pedestrians need a shoulder (road.shoulder_width_m = {rd.shoulder_width_m:g} m)")
