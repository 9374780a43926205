"""The interaction clips are honest: my right hand's future depends on the context (the partner's
approach, where the objects are), not on my hands' recent motion (SPEC §3).

A ridge regression (:mod:`ego_lightning.world.probe`) predicts my_right's box centre 30 frames ahead from a
10-frame window. Seeing only my hands' boxes it must do clearly worse on held-out clips than the same
regression that also sees the partner's and the objects' positions (from the annotation's ``context``).
Labels only; nothing is rendered. Errors are mean pixel distances in the 1280x720 plane (SPEC §5).
"""

from __future__ import annotations

from ego_lightning.world.probe import probe

K = 10
N_TRAIN, N_TEST = 64, 32  # clips, half of each task; split by clip (train seeds 0.., test seeds 1000..)
MAX_RATIO = 0.75


def test_context_predicts_my_right_hand_better_than_my_hands_alone():
    e = probe(K, N_TRAIN, N_TEST)
    print(f"\nworld honesty ({N_TRAIN} train / {N_TEST} test clips, {e['windows']} test windows, K={K}; "
          f"my_right centre error, px in 1280x720):\n  no motion   {e['no_motion']:7.1f}\n"
          f"  hands only  {e['hands']:7.1f}\n  + context   {e['context']:7.1f}\n"
          f"  ratio context/hands = {e['ratio']:.3f} (must be <= {MAX_RATIO})")
    assert e["ratio"] <= MAX_RATIO
    assert e["context"] < e["no_motion"]


def test_the_scene_at_frame_t_alone_already_tells_the_future(capsys):
    """K=1: no hand history, no approach speed; the partner's size and the objects still carry the future. (The
    probe CLI prints the same rows; README "Figures" quotes them.)"""
    from ego_lightning.world.probe import main

    assert main(["--history", "1", "--train", str(N_TRAIN), "--test", str(N_TEST)]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1].split("|")
    no_motion, hands, context = (float(row[i]) for i in (2, 3, 4))
    assert context <= MAX_RATIO * hands and context < no_motion
