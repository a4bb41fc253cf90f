"""The leader's brain, in sub-packages by purpose (imports point down this list):

* ``runtime``  -- what flies on the leader's companion computer (numpy + follower_firmware);
* ``bridge``   -- the runtime's view of a ``swarm_sitl`` scenario and SITL episode;
* ``learning`` -- rewards, sim core, envs, PPO family, SB3, policy files, evaluation;
* ``sitl``     -- the SITL harness and the terminal ground station;
* ``bench``    -- benchmarks;
* ``commands`` and ``cli`` -- the ``swarm`` console script.
"""
