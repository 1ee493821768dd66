"""Reinforcement-learning agents trained with stable-baselines3 (see ``train.py``)."""
