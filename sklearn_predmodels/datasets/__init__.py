"""Simulators (the embedded default data) and loaders for real data."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_panoramic_world": ["make_panoramic_world"],
        "_localization_loaders": ["load_victoria_park", "load_tuc_labyrinth"],
        "_aaa_scans": ["make_aaa_scans", "make_aaa_cohort"],
        "_mdc_growth": [
            "simulate_mdc_growth",
            "translate_mdc",
            "merge_second_peak",
            "elastin_damage",
            "resample_mdc_times",
        ],
        "_scan_schedules": ["draw_scan_intervals", "make_scan_schedules"],
        "_mdc_windows": ["make_mdc_windows"],
        "_aaa_loaders": ["load_aneurysm_screening", "load_vmtk_aorta"],
    },
)
