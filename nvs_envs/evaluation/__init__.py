"""CALVIN's long-horizon evaluation on the desk: the fixed chains, the evaluation reset, the
agent protocol, ``nvs_envs/DeskChain-v0``, the parallel resumable runner and its reports."""

from nvs_envs.evaluation.agents import Agent, AgentSource, CallableAgent, RandomAgent, SB3Agent, check_agent_spec
from nvs_envs.evaluation.chain_env import DeskChainEnv
from nvs_envs.evaluation.eval_reset import eval_scene_obs
from nvs_envs.evaluation.results import compare_table, format_table, success_rates, summarize
from nvs_envs.evaluation.runner import NVS_WRAPPER, EvalConfig, WrapperSpec, chain_seed, evaluate, run_chain
from nvs_envs.evaluation.sequences import CHAIN_LEN, NUM_CHAINS, Chain, chains_digest, sample_chains

__all__ = [
    "CHAIN_LEN", "NUM_CHAINS", "NVS_WRAPPER", "Agent", "AgentSource", "CallableAgent", "Chain", "DeskChainEnv",
    "EvalConfig", "RandomAgent", "SB3Agent", "WrapperSpec", "chain_seed", "chains_digest", "check_agent_spec",
    "compare_table", "evaluate", "eval_scene_obs", "format_table", "run_chain", "sample_chains",
    "success_rates", "summarize",
]
