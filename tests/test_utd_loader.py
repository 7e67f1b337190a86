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


def test_swapped_utd_files_are_named_as_swapped(tmp_path):
    # "no variable 'd_iner' (found: d_skel); is this a UTD-MHAD file?" for --utd SKEL INER
    import numpy as np
    import pytest
    from scipy.io import savemat

    from handfuse_app.errors import DataError
    from handfuse_app.utd_mhad import load_utd

    savemat(tmp_path / "a_inertial.mat", {"d_iner": np.zeros((150, 6))})
    savemat(tmp_path / "a_skeleton.mat", {"d_skel": np.zeros((20, 3, 40))})
    savemat(tmp_path / "other.mat", {"data": np.zeros(3)})
    with pytest.raises(DataError, match="the files are given as --utd INERTIAL.mat "
                                        "SKELETON.mat, in that order"):
        load_utd(tmp_path / "a_skeleton.mat", tmp_path / "a_inertial.mat")
    with pytest.raises(DataError, match=r"\(found: data\); is this a UTD-MHAD file\?"):
        load_utd(tmp_path / "other.mat", tmp_path / "a_skeleton.mat")


def test_a_directory_given_as_a_utd_file_is_named_as_one(tmp_path):
    # loadmat looked for '<dir>.mat' and said "No such file or directory: 'sess.mat'"
    import pytest

    from handfuse_app.errors import DataError
    from handfuse_app.utd_mhad import load_utd

    (tmp_path / "sess").mkdir()
    with pytest.raises(DataError) as info:
        load_utd(tmp_path / "sess", tmp_path / "sess")
    assert str(info.value) == f"{tmp_path / 'sess'}: is a directory, not a UTD-MHAD .mat file"


def test_a_variable_that_is_not_real_numbers_is_bad_input(tmp_path, capsys):
    # fuse --utd with d_iner saved as text ended in a ValueError traceback (exit 1); as
    # complex numbers it was fused from their real parts without a word
    import numpy as np
    from scipy.io import savemat

    from handfuse_app.cli import main

    skeleton = tmp_path / "a_skeleton.mat"
    savemat(skeleton, {"d_skel": np.zeros((20, 3, 40))})
    for kind, value in [("text", "hello"), ("complex numbers", np.ones((150, 6)) * 1j),
                        ("a cell array", np.array([[1.0, 2.0], [3.0]], dtype=object))]:
        inertial = tmp_path / "a_inertial.mat"
        savemat(inertial, {"d_iner": value})
        code = main(["fuse", "--utd", str(inertial), str(skeleton),
                     "--out", str(tmp_path / "t.csv")])
        err = capsys.readouterr().err
        assert code == 2
        assert err == (f"handfuse-capture fuse: {inertial}: d_iner holds {kind}, not real "
                       "numbers; is this a UTD-MHAD file?\n")
    savemat(inertial, {"d_iner": np.zeros((150, 6))})
    savemat(skeleton, {"d_skel": "hello"})
    assert main(["fuse", "--utd", str(inertial), str(skeleton),
                 "--out", str(tmp_path / "t.csv")]) == 2
    assert "d_skel holds text" in capsys.readouterr().err


def test_a_trial_in_raw_counts_or_millimetres_is_bad_input(tmp_path):
    # imu.csv and kinect.csv refuse such values; a .mat trial holding them was fused
    # without a word (accelerations of 2000 "g", a wrist 2 km from the camera)
    import numpy as np
    import pytest
    from scipy.io import savemat

    from handfuse_app.errors import DataError
    from handfuse_app.utd_mhad import load_utd

    n = 150
    inertial = np.column_stack([np.tile([0, 0, 1.0], (n, 1)), np.full((n, 3), 20.0)])
    skeleton = np.zeros((20, 3, 40))
    skeleton[:, 2, :] = 2.0
    skeleton[:, :, 5] = np.nan  # a lost frame is no value to judge
    paths = {name: tmp_path / f"{name}.mat" for name in
             ("iner", "counts", "spin", "skel", "mm")}
    savemat(paths["iner"], {"d_iner": inertial})
    savemat(paths["counts"], {"d_iner": inertial * 2048})
    savemat(paths["spin"], {"d_iner": inertial * [1, 1, 1, 300, 300, 300]})
    savemat(paths["skel"], {"d_skel": skeleton})
    savemat(paths["mm"], {"d_skel": skeleton * 1000})
    assert len(load_utd(paths["iner"], paths["skel"]).imu.t_s) == n
    for inertial_name, skeleton_name, message in [
            ("counts", "skel", "counts.mat: d_iner acceleration reaches 2048, not plausible "
                               "in g (raw counts?)"),
            ("spin", "skel", "spin.mat: d_iner angular rate reaches 6000, not plausible in "
                             "deg/s (raw counts?)"),
            ("iner", "mm", "mm.mat: d_skel reaches 2000 m from the camera, not plausible in "
                           "metres (millimetres?)")]:
        with pytest.raises(DataError) as info:
            load_utd(paths[inertial_name], paths[skeleton_name])
        assert str(info.value).endswith(message), str(info.value)


def test_a_skeleton_that_never_tracks_the_wrist_is_bad_input(tmp_path, capsys):
    # kinect.csv with every row state 0 is refused; such a trial (every wrist frame NaN or
    # 0 0 0) was fused to a track sitting at the camera, 0 0 0, exit 0
    import numpy as np
    from scipy.io import savemat

    from handfuse_app.cli import main

    inertial = tmp_path / "a_inertial.mat"
    skeleton = tmp_path / "a_skeleton.mat"
    savemat(inertial, {"d_iner": np.column_stack([np.tile([0, 0, 1.0], (150, 1)),
                                                  np.zeros((150, 3))])})
    frames = np.ones((20, 3, 40))
    frames[10] = np.nan
    frames[10, :, :5] = 0.0
    savemat(skeleton, {"d_skel": frames})
    out = tmp_path / "t.csv"
    assert main(["fuse", "--utd", str(inertial), str(skeleton), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (f"handfuse-capture fuse: {skeleton}: no frame tracks "
                                       "the right wrist (joint 11: every one NaN or 0 0 0)\n")
    assert not out.exists()
