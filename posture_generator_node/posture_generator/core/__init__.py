"""The posture generator's core: plain Python (Pinocchio, coal, Ipopt), no ROS."""
from .errors import RequestError
from .generator import PostureGenerator
from .library import ModelLibrary
from .system import System

__all__ = ["ModelLibrary", "PostureGenerator", "RequestError", "System"]
