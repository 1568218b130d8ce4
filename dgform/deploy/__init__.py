"""The paper's deployment loop: frame -> graph -> policy -> LQT -> robot, rollout by rollout."""
