"""colcon runs setup.py for ament_python packages; all metadata lives in setup.cfg."""

from setuptools import setup

setup()
