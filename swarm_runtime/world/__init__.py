"""Simulated world: formation flight through a forest and the drones' sensors."""

from swarm_runtime.world.simulator import DroneSensors, World, WorldFrame

__all__ = ["DroneSensors", "World", "WorldFrame"]
