"""Sub-commands of ``pacp`` that drive the codec itself (encode, decode, info)."""
