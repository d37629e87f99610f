"""The paper's Table 5 and training budget, which RESULTS.md sets beside ours."""

# The paper's Table 5 (20 test runs; "/" = never reached the target).
PAPER = {
    "static": {"SAC": ("153 ± 35", "2.42 ± 0.82", "2.20 ± 0.28", "10.35 ± 1.30", "100%"),
               "DDPG": ("221 ± 123", "1.36 ± 1.41", "1.76 ± 0.47", "10.90 ± 1.34", "75%"),
               "PPO": ("/", "0.60 ± 0.16", "1.02 ± 0.27", "12.61 ± 1.17", "0%")},
    "dynamic": {"SAC": ("147 ± 16", "1.27 ± 0.39", "1.54 ± 0.28", "9.95 ± 1.60", "100%"),
                "DDPG": ("238 ± 33", "1.15 ± 0.58", "0.13 ± 0.06", "11.59 ± 1.23", "100%"),
                "PPO": ("157 ± 10", "0.00 ± 0.10", "0.81 ± 0.36", "12.87 ± 1.03", "50%")},
}
PAPER_STEPS = 2000 * 600  # the paper trained 2000 episodes of 600 steps
