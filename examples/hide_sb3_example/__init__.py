"""An installable bring-your-own controller for hide (see ``docs/bring-your-own.md`` in hide).

``hide_sb3_example.layers`` defines the layer type ``hide_sb3_example.sac_her`` (entry point in the
``hide.layers`` group); ``python -m hide_sb3_example.train`` trains it with Stable-Baselines3's SAC and
hindsight experience replay on hide's ball body and exports an artifact that ``hide import`` publishes.
"""

__version__ = "0.1.0"
