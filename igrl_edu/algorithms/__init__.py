"""The paper's algorithms, one file each: imitation (Alg. 1), policy_gradient (Alg. 2), ppo, rri, ibrl."""
