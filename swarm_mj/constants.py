"""Asset paths and MJCF element names shared by the simulator, the env and the renderers."""

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
QUADROTOR_XML = ASSETS_DIR / "quadrotor.xml"
ARENA_XML = ASSETS_DIR / "arena.xml"

GRAVITY = 9.81
DRONE_PREFIX = "uav_"  # attached copies are named uav_0/, uav_1/, ... by dm_control.mjcf
OBSTACLE_PREFIX = "obstacle_"
TARGET_BODY = "target"
OVERVIEW_CAMERA = "overview"
EYE_CAMERA = "eye"  # each drone's forward camera (quadrotor.xml); a ring adds eye_<k> beside it
AGENT_NAME = "uav_{}"  # PettingZoo agent names
# crash_kind codes in info (the env contract): why a drone left the episode
CRASH_NONE, CRASH_OBSTACLE, CRASH_DRONE, CRASH_FLOOR, CRASH_REGION = 0, 1, 2, 3, 4
