"""The training log line: the paper's metrics once an episode has finished, the reward per step before."""

import math

from flysquirrel.learn.train import progress_line


def test_no_episode_finished_yet_says_so_and_gives_the_reward_per_step():
    row = {"return": math.nan, "v_B": math.nan, "v_E": math.nan, "decreased_velocity": math.nan,
           "reward_speed_at_b": 0.0125, "reward_speed_decrease": 0.0, "reward_action_rate": -0.0025}
    line = progress_line(2, 4, row, 3.2)
    # 0.0125 + 0 - 0.0025 = 0.0100 per step
    assert line == ("iteration 2/4: no episode finished yet; reward per step 0.0100 (speed_at_b 0.0125, "
                    "speed_decrease 0.0000, action_rate -0.0025), 3 s")
    assert "nan" not in line


def test_finished_episodes_give_the_paper_metrics():
    row = {"return": 60.5, "v_B": 4.0, "v_E": 1.5, "decreased_velocity": 2.5, "reward_speed_at_b": 0.1}
    assert progress_line(4, 4, row, 10.0) == "iteration 4/4: return 60.500, v_B 4.000, v_B - v_E 2.500 m/s, 10 s"
