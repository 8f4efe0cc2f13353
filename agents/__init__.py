"""Learning algorithms of Zheng & Wu (2021): DDPG operation policies, DQN/DDQN master, replay, noise.

Import from the submodules (``agents.ddpg.DDPG``, ``agents.dqn.DQN``, ``agents.config``,
``agents.replay.ReplayBuffer``, ``agents.checkpoint``); nothing heavy is imported here.
"""
