# The protocol of Oudshoorn, Kolekar, Abbink & Petermeijer (2018), see shared design
# science.md "Protocol". Three blocks (one per condition) of three trials: a training trial,
# then the normal (3 m) and the wide (5 m) road in the sequence's width order.
# Ours (the paper does not say): the training trial drives the normal 3 m road, and the
# questionnaires follow training trials too (the paper: "after every trial").
name: oudshoorn2018
title: "TLC-based vs reference-based haptic steering guidance (Oudshoorn et al. 2018)"
reference: >-
  Oudshoorn, M., Kolekar, S., Abbink, D. A., & Petermeijer, S. M. (2018). Design of
  time-to-lane-crossing based haptic steering guidance. Proc. HFES Europe Chapter, 105-118.
target_participants: 24
conditions:
  - name: MAN
    law: man
    label: "Manual driving, no guidance torque"
  - name: REF
    law: ref
    label: "Reference-based guidance (Mulder, Abbink & Boer 2012), paper Eq. 20"
  - name: TLC
    law: tlc
    label: "TLC-based guidance, paper Eqs. 21-24"
lane_widths:
  normal: 3.0
  wide: 5.0
block:
  trials:
    - kind: training
      lane_width: normal
    - kind: test
      width_order_position: 0
    - kind: test
      width_order_position: 1
counterbalancing:
  # 3! condition orders x 2 width orders = 12 sequences; 24 participants use each twice.
  condition_order: full
  width_orders:
    - [normal, wide]
    - [wide, normal]
questionnaires:
  - name: nasa_tlx
    after: every_trial
  - name: nausea
    after: every_trial
  - name: van_der_laan
    after: guidance_trial
tlx_weighted: false
breaks:
  after_each_block: true
  duration: 300.0
stop_rules:
  - questionnaire: nausea
    item: level
    at_or_above: 4
trial:
  road: oudshoorn2018
  duration: null
  speed: 36.111111111111114
