"""Simulated world: formation flight through a forest and the drones' sensors."""

from swarm_runtime.world.simulator import DroneSensors, World, WorldFrame
from swarm_runtime.world.trajectory import drone_poses_w, planned_initial_poses

__all__ = ["DroneSensors", "World", "WorldFrame", "drone_poses_w", "planned_initial_poses"]
