"""Person figures of the synthetic scenes and the demo's scene preset."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.data.figures import PersonLook, person_figure
from polycepta.data.scenes import people_crossing_scenario
from polycepta.data.synthetic import SyntheticConfig, render_sequence, simulate_objects

LOOK = PersonLook(
    shirt=(200, 0, 0), stripe=None, trousers=(0, 0, 90), skin=(240, 190, 160), hair=(20, 20, 20)
)


def test_person_figure_places_head_shirt_and_trousers():
    texture, mask = person_figure(100, 40, LOOK)
    assert texture.shape == (100, 40, 3) and mask.shape == (100, 40)
    # Hand-placed rows/columns of the layout: hair at the top centre (rows 0-6), skin below it,
    # shirt on the chest (rows 14-53), trousers on a leg (rows 53-95), shoes at the bottom.
    assert tuple(texture[2, 20]) == (20, 20, 20)
    assert tuple(texture[10, 20]) == (240, 190, 160)
    assert tuple(texture[30, 20]) == (200, 0, 0)
    assert tuple(texture[70, 14]) == (0, 0, 90)
    assert mask[98, 14] and not mask[98, 20]  # two shoes, a gap between the legs
    # The background shows beside the head and between the legs.
    assert not mask[5, 0] and not mask[5, 39] and not mask[70, 20]
    assert 0.4 < mask.mean() < 0.8


def test_person_figures_leave_the_background_visible():
    config = SyntheticConfig(name="P", n_frames=3, width=320, height=240, figure="person", seed=3)
    frames, gt, _ = render_sequence(config)
    background = frames.background.astype(int)
    image = frames.render(1).astype(int)
    x1, y1 = gt.box[gt.frame == 1][0, :2].astype(int)
    corner = image[max(y1, 0) + 1, max(x1, 0) + 1]  # top-left corner of a box: no figure there
    assert np.abs(corner - background[max(y1, 0) + 1, max(x1, 0) + 1]).max() <= 6  # pixel noise


def test_crossing_partners_wear_different_shirts():
    objects = simulate_objects(people_crossing_scenario(0, n_frames=150))
    meets = np.unique(objects.crossing_meet[objects.crossing_meet >= 0])
    assert len(meets) >= 4
    for meet in meets:
        a, b = np.flatnonzero(objects.crossing_meet == meet)
        chest_a = objects.textures[a][
            objects.textures[a].shape[0] // 3, objects.textures[a].shape[1] // 2
        ]
        chest_b = objects.textures[b][
            objects.textures[b].shape[0] // 3, objects.textures[b].shape[1] // 2
        ]
        assert np.abs(chest_a.astype(int) - chest_b.astype(int)).max() > 40


def test_bad_figure_and_background_are_refused():
    with pytest.raises(ValueError, match="figure"):
        SyntheticConfig(figure="robot")
    with pytest.raises(ValueError, match="background_saturation"):
        SyntheticConfig(background_saturation=1.5)


@pytest.mark.slow
def test_appearance_beats_motion_only_on_the_demo_scene(tmp_path):
    """The claim of `polycepta demo`: on its test scene, the default reid cue on the shipped
    backbone scores higher HOTA (by more than 1) and fewer identity switches than motion only."""
    from polycepta.data.synthetic import write_sequence
    from polycepta.eval.metrics import evaluate
    from polycepta.io.mot import load_sequence, write_results
    from polycepta.tracking.build import AppearanceOptions, build_tracker
    from polycepta.tracking.config import TrackerConfig
    from polycepta.tracking.sequence import track_sequence

    folder = write_sequence(tmp_path, people_crossing_scenario(2, "SYN-TEST", 300))
    seq = load_sequence(folder, with_gt=False)
    dirs = {}
    for cue in ("none", "reid"):
        tracker = build_tracker(TrackerConfig(), AppearanceOptions(cue=cue), seq.info.frame_rate)
        dirs[cue] = tmp_path / cue
        write_results(dirs[cue] / "SYN-TEST.txt", track_sequence(seq, tracker, progress=False))
    result = evaluate([folder], dirs)
    none, reid = result.combined("none"), result.combined("reid")
    # 58.1 -> 59.5 HOTA, 14 -> 8 switches (the scene's slow occluding crossings are easy for
    # motion alone, which took it from 55.5 before them)
    assert reid["HOTA"] > none["HOTA"] + 1, (none, reid)
    assert reid["IDSW"] < none["IDSW"], (none, reid)
