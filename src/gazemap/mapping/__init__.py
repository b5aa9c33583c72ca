"""Gaze mapping: time alignment, homographies applied to gaze, AOIs, occlusion, outputs."""

from .aoi import AOI, load_aois, whole_image_aoi
from .config import MapConfig
from .engine import chunk_numbers, map_recording, register_chunks
from .jobs import cache_keys
from .keyframe import keyframe_planes, map_keyframe
from .output import planned_files, read_result, write_result
from .result import MappingResult

__all__ = ["AOI", "MapConfig", "MappingResult", "cache_keys", "chunk_numbers", "keyframe_planes",
           "load_aois", "map_keyframe", "map_recording", "planned_files", "read_result",
           "register_chunks", "whole_image_aoi", "write_result"]
