"""The ranking agent's offline side: training data from the tables, training, evaluation, report.

- :mod:`poseagent.ranking.data`: profile + candidate tables → :class:`RankingData` arrays;
- :mod:`poseagent.ranking.train`: the XGBoost ranker (DESIGN.md's hyperparameters), labels;
- :mod:`poseagent.ranking.metrics`: Rank-k, Oracle@k, NDCG, win fractions;
- :mod:`poseagent.ranking.evaluate`: the scene-disjoint protocol over all planners;
- :mod:`poseagent.ranking.report`: Markdown, JSON and plots.

The online side (the planner the agent loop calls) is
:class:`policies.learned_ranker.LearnedRanker`.
"""
