"""Sample images shipped with pacp (installed as the data package ``pacp_samples``); licences beside them.

Dash-camera frames (480x270, Udacity, MIT) and CID22 crops (320x320,
Cloudinary, CC BY-SA 4.0).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The folder of sample images, in a checkout and in an installed pacp alike.
SAMPLES = Path(str(files(__name__)))
