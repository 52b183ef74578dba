"""smartmocap: joint estimation of human and camera motion from uncalibrated RGB cameras.

A reimplementation of SmartMocap (Saini, Huang, Black, Ahmad, RA-L 2023). See
``docs/ARCHITECTURE.md`` for the layout and the data flow.
"""

__version__ = "0.1.0"
