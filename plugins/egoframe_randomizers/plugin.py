"""Registers the built-in randomizers (kind ``randomizer``). Imports nothing heavy."""

from __future__ import annotations

import egoframe

_PKG = "egoframe_randomizers"

#: name -> (class, config class, description). Table 1 of the supplement, one row each.
RANDOMIZERS = {
    "texture_crop": ("TextureCrop", "TextureCropConfig", "texture crop ratio U[0.1, 1] (episode)"),
    "texture_rotation": ("TextureRotation", "TextureRotationConfig", "texture rotation U[-pi, pi] rad (episode)"),
    "texture_translation": ("TextureTranslation", "TextureTranslationConfig", "texture translation U[-3, 3] m on both axes (episode)"),
    "brightness": ("Brightness", "BrightnessConfig", "frame brightness factor U[0.1, 10], p 0.5 (frame; training-time by default)"),
    "blur": ("Blur", "BlurConfig", "per-frame Gaussian blur, odd kernel U[3, 41], sigma U[0.1, 5], p 0.5 (frame; training-time by default)"),
    "torque_limit": ("TorqueLimit", "TorqueLimitConfig", "motor torque limit U[1.5, 2] N·m per joint (step)"),
    "torque_scale": ("TorqueScale", "TorqueScaleConfig", "multiplier U[0.83, 1.11] of the robot's own torque limits per joint (step; Table 1's range for robots of any size)"),
    "position_noise": ("PositionNoise", "PositionNoiseConfig", "motor position noise N(0, 0.05) rad on joint targets (step)"),
    "friction": ("Friction", "FrictionConfig", "ground friction U[0.5, 0.99] (episode)"),
}


@egoframe.hookimpl
def egoframe_register(registrar):
    for name, (cls, cfg, description) in RANDOMIZERS.items():
        registrar.add(
            "randomizer", name, f"{_PKG}.randomizers:{cls}", config=f"{_PKG}.config:{cfg}", description=description
        )
