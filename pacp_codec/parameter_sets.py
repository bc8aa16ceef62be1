"""The parameter sets of the modulated autoencoder that a fine-tuning can adapt (``pacp finetune --adapt``). Imports no torch."""

from __future__ import annotations

from .errors import ConfigError

#: name -> (prefixes of the parameter names in the set, what it is). ``--adapt`` takes one name or
#: several joined by commas (their union).
PARAMETER_SETS: dict[str, tuple[tuple[str, ...], str]] = {
    "all": (("",), "every parameter: both transforms, both modulation networks and the entropy model"),
    "encoder": (("g_a.", "gdn.", "modulation."), "the analysis transform (convolutions, GDNs, its modulation network)"),
    "decoder": (("g_s.", "igdn.", "demodulation."),
                "the synthesis transform (deconvolutions, IGDNs, its demodulation network)"),
    "modulation": (("modulation.", "demodulation."), "the two modulation networks (the λ-dependent channel gains)"),
    "entropy": (("entropy_bottleneck.",), "the factorized entropy model (its densities and quantiles)"),
}


def parse_sets(spec: str | list[str] | tuple[str, ...]) -> list[str]:
    """``"decoder"`` or ``"modulation,entropy"`` (or a list of names) as the list of set names;
    :class:`ConfigError` for an unknown one or one that is not a string."""
    if not isinstance(spec, (str, list, tuple)) or not all(isinstance(s, str) for s in spec):
        raise ConfigError(f"parameter sets must be a name or a list of names, got {spec!r:.60}")
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    unknown = [n for n in names if n not in PARAMETER_SETS]
    if unknown or not names:
        raise ConfigError(f"unknown parameter set(s) {', '.join(unknown) or repr(spec)} "
                          f"(known: {', '.join(PARAMETER_SETS)}; join several with commas)")
    return list(dict.fromkeys(names))


def matches(name: str, sets: list[str]) -> bool:
    """Whether the parameter ``name`` is in the union of ``sets``."""
    return name.startswith(tuple(p for s in parse_sets(sets) for p in PARAMETER_SETS[s][0]))
