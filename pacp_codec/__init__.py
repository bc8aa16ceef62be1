"""pacp_codec: the modulated autoencoder, its bitstream format, the λ table and export."""

__version__ = "0.1.0"
