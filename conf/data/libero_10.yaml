# libero_10 (LIBERO-Long, docs/libero.md): as libero_spatial.yaml, another LIBERO suite. Its scripted
# experts (uvt.sim.libero.compose) cover 8 of its 10 tasks, so collection and the in-training evaluation
# run those 8 by default; docs/libero.md says why the other two are left out. Evaluate a checkpoint on all
# ten with `python eval.py ckpt_path=... eval=libero eval.suite=libero_10`; with your own LIBERO files
# (data.demos_dir) set data.tasks=null to train on all ten.
defaults:
  - libero_spatial
  - _self_

suite: libero_10
tasks:
  - LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket
  - LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket
  - KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it
  - KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it
  - LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate
  - STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy
  - LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate_and_put_the_chocolate_pudding_to_the_right_of_the_plate
  - LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket
