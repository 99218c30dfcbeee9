"""Shared test configuration; the real-data helpers live in ``fvr_testdata.py`` (import it, not conftest).

The spectra cache (``fvr_core.cache``) of everything the tests start goes to a folder of this test session,
never the user's cache: set here, before any test imports the package, and removed at the end.
"""

import os
import shutil
import tempfile

import pytest

_CACHE = tempfile.mkdtemp(prefix="fvr-test-cache-")
os.environ["FVR_CACHE_DIR"] = _CACHE
_CONFIG = tempfile.mkdtemp(prefix="fvr-test-config-")  # the user's presets file (app.presets) likewise
os.environ["FVR_CONFIG_DIR"] = _CONFIG


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_CACHE, ignore_errors=True)
    shutil.rmtree(_CONFIG, ignore_errors=True)


#: the fast tier (``pytest -m "not gui and not slow"``, run first by .ci/run) leaves out these tests, each of which
#: took 2 s or more (``--durations``) on the 2-core CI machine: fuzzing, subprocesses of ``fvr render``, cache
#: builds, real CTs. Parametrized ones in SAMPLED keep their first case in the fast tier.
SLOW_TESTS = {
    "benchmarks/test_bench_smoke.py": "*",
    "fvr_core/io/test_fuzz.py": "*",
    "fvr_core/test_cli.py": "*",
    "fvr_core/test_crop.py": {"test_fvr_render_crop_mm_writes_the_crop_in_the_sidecar"},
    "fvr_core/test_cache.py": "*",
    "fvr_core/test_fuzz_api.py": {
        "test_api_gives_an_image_or_a_clear_error",
        "test_refined_images_equal_the_closed_form_projection",
    },
    "fvr_core/test_renderer.py": {
        "test_axis_view_equals_direct_sum",
        "test_slice_interpolation_matches_exact_dft",
        "test_refine_makes_the_settled_transfer_function_exact",
        "test_transfer_change_reuses_view",
        "test_render_from_background_thread_while_reading",
        "test_a_prebuilt_basis_with_exact_edges_renders_them",
        "test_nothing_kept_has_no_relative_error",
        "test_every_one_of_the_m_spectra_matches_its_exact_dft",
        "test_first_frame_of_a_view_equals_its_later_frames",
        "test_refine_cancel_keeps_previous_state",
        "test_geometry_is_remembered_but_follows_every_argument",
        "test_band_limited_spectra_match_exact_dft_inside_the_band",
    },
    "fvr_core/test_input_contract.py": {
        "test_zoomed_or_off_centre_images_do_not_wrap_around",
        "test_a_centre_that_is_not_a_finite_point_is_refused",
        "test_huge_values_with_huge_voxels_are_refused_before_rendering",
        "test_a_float16_volume_is_read_as_float32",
        "test_a_two_valued_volume_opens_with_a_threshold_that_keeps_its_object",
        "test_values_too_small_for_float32_are_refused_not_rendered_black",
        "test_nan_voxels_are_refused_without_corrupting_memory",
        "test_a_big_endian_volume_renders_as_the_native_one",
        "test_a_non_finite_image_is_never_returned",
        "test_a_centre_far_outside_the_volume_is_refused_not_wrapped",
    },
    "fvr_core/test_display.py": {"test_two_concurrent_renders_to_one_output"},
    "fvr_core/test_exactness.py": {
        "test_a_floor_just_below_the_data_minimum_keeps_the_image",
        "test_any_floor_at_or_below_the_minimum_gives_the_exact_settled_image",
        "test_settled_images_are_exact_at_the_default_cli_geometry",
        "test_float_refinement_is_exact",
        "test_settled_images_are_exact_at_the_image_nyquist_frequency",
    },
    "fvr_core/test_shading.py": {"test_shading_is_the_projection_of_the_gradient_along_the_light"},
    "fvr_core/test_bands.py": {
        "test_exact_edges_bring_a_bone_threshold_within_five_percent",
        "test_splat_matches_a_numpy_brute_force_at_oblique_views",
        "test_bands_are_corrected_only_where_they_hold_enough_of_the_mass",
    },
    "fvr_core/test_antialias.py": {"test_fvr_render_antialias_is_recorded", "test_a_thin_slab_stops_ringing_negative"},
    "fvr_core/io/test_io_real_files.py": {
        "test_cthead_first_file_and_glob_give_the_same_volume",
        "test_real_file",
        "test_dicom_folder_series_listing",
    },
    "fvr_core/io/test_io_permissions.py": {"test_unreadable_files_and_folders_say_permission_denied"},
    "fvr_core/io/test_io_dicom.py": {"test_fvr_render_opens_the_chosen_series"},
    "fvr_core/io/test_io_orientation.py": {"test_dicom_series_matches_simpleitk"},
    "fvr_core/test_transfer_views_basis.py": {"test_bases_reproduce_a_constant_weight_and_approximate_steps"},
}
SAMPLED = {
    "test_axis_view_equals_direct_sum",
    "test_slice_interpolation_matches_exact_dft",
    "test_every_one_of_the_m_spectra_matches_its_exact_dft",
    "test_settled_images_are_exact_at_the_image_nyquist_frequency",
    "test_shading_is_the_projection_of_the_gradient_along_the_light",
}
_HERE = os.path.dirname(os.path.abspath(__file__))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    seen: set[str] = set()
    for item in items:
        rel = os.path.relpath(str(item.path), _HERE).replace(os.sep, "/")
        names = SLOW_TESTS.get(rel)
        name = getattr(item, "originalname", item.name)
        if names is None or (names != "*" and name not in names):
            continue
        if name in SAMPLED and name not in seen:
            seen.add(name)  # the first case stays in the fast tier
            continue
        item.add_marker(pytest.mark.slow)
