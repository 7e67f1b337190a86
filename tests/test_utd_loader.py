"""The UTD-MHAD loader: what it says about the files it is given."""


def test_utd_files_of_different_trials_are_named_in_a_warning(tmp_path):
    import numpy as np
    from scipy.io import savemat

    from handfuse_app.inputs import input_warnings
    from handfuse_app.utd_mhad import load_utd

    n = 150
    savemat(tmp_path / "a9_s1_t1_inertial.mat",
            {"d_iner": np.column_stack([np.tile([0, 0, 1.0], (n, 1)), np.zeros((n, 3))])})
    skeleton = np.zeros((20, 3, 40))
    skeleton[:, 2, :] = 2.0
    for trial in ("a9_s1_t1", "a10_s1_t1"):
        savemat(tmp_path / f"{trial}_skeleton.mat", {"d_skel": skeleton})
    same = load_utd(tmp_path / "a9_s1_t1_inertial.mat", tmp_path / "a9_s1_t1_skeleton.mat")
    assert not any("different trials" in w for w in input_warnings(same))
    mixed = load_utd(tmp_path / "a9_s1_t1_inertial.mat", tmp_path / "a10_s1_t1_skeleton.mat")
    assert any("name different trials (a9_s1_t1 and a10_s1_t1)" in w
               for w in input_warnings(mixed))
