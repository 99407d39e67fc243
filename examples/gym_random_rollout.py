"""Random actions in the Gymnasium pedipulation env: the single env, then the vector env.

    python examples/gym_random_rollout.py [--steps 200] [--num-envs 8]

Needs the [gym] extra: pip install -c constraints.txt -e '.[gym]'. See docs/gym.md.
"""

import argparse

import gymnasium
import numpy as np
from pedibench.learned.gym_env import ENV_ID, register_envs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200, help="policy steps (0.02 s each)")
    p.add_argument("--num-envs", type=int, default=8, help="worlds in the vector env")
    args = p.parse_args()

    register_envs()  # explicit: gymnasium >= 1.0 loads no plugins, and pedibench registers nothing on import

    # One world, the plain gymnasium.Env loop.
    env = gymnasium.make(ENV_ID, robot="anymal_c")
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    total, episodes = 0.0, 0
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        if terminated or truncated:  # terminated: the base hit the ground or tipped; truncated: 12 s over
            episodes += 1
            obs, info = env.reset()
    print(
        f"single env: {args.steps} steps, {episodes} episodes ended, mean reward per step {total / args.steps:.3f}, "
        f"last foot error {info['err_m']:.3f} m"
    )
    env.close()

    # N worlds in one batched MuJoCo rollout (gymnasium.vector API, same-step autoreset).
    envs = gymnasium.make_vec(ENV_ID, num_envs=args.num_envs, vectorization_mode="vector_entry_point")
    envs.action_space.seed(0)
    obs, info = envs.reset(seed=0)
    rewards, ended = [], 0
    for _ in range(args.steps):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        rewards.append(reward)
        ended += int(np.sum(terminated | truncated))  # those worlds already started again; see info["final_obs"]
    print(
        f"vector env: {args.num_envs} worlds x {args.steps} steps, {ended} episodes ended, "
        f"mean reward per step {np.mean(rewards):.3f}"
    )
    envs.close()


if __name__ == "__main__":
    main()
