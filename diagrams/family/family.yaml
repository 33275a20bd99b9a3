# A generated family of arms and control periods (docs/suite.md, 'A family of arms'):
# 24 random serial arms of 2-7 joints, each with one control period (1, 2 or 5 ms) and one
# reference kind (a sinusoid or minimum-jerk moves), under four conditions (an exact model,
# controller masses x0.7 and x1.3, an unknown tip payload picked up at 40 % of the run):
# 96 members. No member has a random source, so one seed is every seed:
#   sot2-drake suite --family diagrams/family/family.yaml --seeds 1
#   sot2-drake family diagrams/family/family.yaml --write out/family   (then sot2-drake run)
# Every unset key has its default (sot2_drake.scenario.family.FamilyConfig); scenario keys
# beside family: (smc:, fuzzy:, logging: ...) apply to every member.
family: {arms: 24, seed: 1}
