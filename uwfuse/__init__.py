"""uwfuse: sonar and video fusion for under-ice vehicle trajectory estimation.

Implements Spears, Howard, West, Collins, "Sonar and Video Fusion for Vehicle Trajectory
Estimation in Under-ice Environments". See docs/design.md for conventions and file formats.
"""

__version__ = "0.1.0"
