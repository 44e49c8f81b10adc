from bench.train_sweep import time_grid_steps


def test_grid_prior_sweep_times_real_optimiser_steps_of_the_named_preset():
    row = time_grid_steps("tiny", 2, 64, steps=2)
    assert row["net"] == "grid-prior" and row["resolution"] == 16 and row["batch"] == 2
    assert row["parameters"] > 1000 and 0 < row["min_s_per_step"] <= row["median_s_per_step"]
    assert row["loss_last"] != row["loss_first"]
