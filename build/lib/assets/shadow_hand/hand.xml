<!-- Entry point for the OpenAI ShadowHand model (robot.xml, shared.xml, shared_asset.xml and meshes/
     are copied unchanged from gymnasium-robotics 1.4.2, gymnasium_robotics/envs/assets/hand and
     stls/hand; see LICENSE.md). assets/scene.py loads this file with mujoco.MjSpec and adapts it. -->
<mujoco model="shadow_hand">
    <compiler angle="radian" coordinate="local" meshdir="meshes"/>
    <include file="shared.xml"/>
    <asset>
        <include file="shared_asset.xml"/>
    </asset>
    <worldbody>
        <include file="robot.xml"/>
    </worldbody>
</mujoco>
